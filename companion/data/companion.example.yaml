# Example settings for `linelander companion --config companion.example.yaml`.
# Every key is optional (defaults shown where changed); environment variables override
# the file: LINELANDER_<SECTION>__<KEY>, e.g. LINELANDER_MAVLINK__URL=udpin:0.0.0.0:14550.
mavlink:
  url: serial:/dev/ttyAMA0:921600     # or tcp:127.0.0.1:5760 (SITL, fake FCU), udpin:…, udpout:…
  system_id: 1                        # the vehicle's
  component_id: 191                   # MAV_COMP_ID_ONBOARD_COMPUTER
  stream_rates_hz: {ATTITUDE: 50, LOCAL_POSITION_NED: 50, RC_CHANNELS: 10,
                    EKF_STATUS_REPORT: 2, SYS_STATUS: 2, WIND: 2, EXTENDED_SYS_STATE: 2}
mqtt:
  host: 127.0.0.1
  vehicle: drone1                     # topic linelander/drone1/cable_pose
cable:
  stamp_clock: unsynced               # or unix, with PTP/chrony-synchronised stamps
  lidar_offset_frd_m: [0.0, 0.0, 0.0]
watchdogs:
  heartbeat_timeout_s: 1.5
  cable_stale_s: 0.5
control:
  rate_hz: 50
  landed_policy: land                 # or hold
  handback_mode: LOITER               # or BRAKE; LOITER only with the throttle stick centred
  throttle_rc_channel: 3              # RCMAP_THROTTLE; off-centre or no RC: BRAKE instead
gating:
  table_path: null                    # the envelope study's gating table (.json/.yaml)
  success_map_path: null              # its success map (.json/.npz); default: PLACEHOLDER
  max_wind_m_s: 5.556
records:
  directory: /var/lib/linelander/records
logging:
  format: auto                        # json when not on a terminal
