# Bench settings: the fake FCU (linelander sim) on TCP 5760 like SITL, Mosquitto with
# authentication, everything on one machine or one compose network.
mavlink:
  url: tcp:sim:5760
mqtt:
  host: mosquitto
  port: 1883
  vehicle: sim
  username: companion
records:
  directory: /var/lib/linelander/records
logging:
  format: json
