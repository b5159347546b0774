# syntax=docker/dockerfile:1.7
# mavlink-routerd for the field stack (compose service mavlink-router). Upstream publishes
# no container image, only the source and release binaries, so this builds the pinned
# release tag the way its README does (meson + ninja, the mavlink C library submodule) and
# keeps only the binary:
#
#   docker compose -p linelander -f deploy/compose.yaml --profile field build mavlink-router
#
# MAVLINK_ROUTER_REF is the upstream release tag; compose tags the image with it
# (linelander-mavlink-router:v4): change both together (tests/deploy/test_compose.py checks).
ARG DEBIAN_RELEASE=bookworm

FROM debian:${DEBIAN_RELEASE}-slim AS build
ARG MAVLINK_ROUTER_REF=v4
RUN apt-get update \
 && apt-get install -y --no-install-recommends ca-certificates git meson ninja-build \
        pkg-config gcc g++ \
 && rm -rf /var/lib/apt/lists/*
RUN git clone --depth 1 --branch "${MAVLINK_ROUTER_REF}" --recurse-submodules \
        https://github.com/mavlink-router/mavlink-router.git /src
WORKDIR /src
# No systemd in the image: name the unit directory instead of asking pkg-config for it.
RUN meson setup --buildtype=release -Dsystemdsystemunitdir=/usr/lib/systemd/system build . \
 && ninja -C build

FROM debian:${DEBIAN_RELEASE}-slim
COPY --from=build /src/build/src/mavlink-routerd /usr/bin/mavlink-routerd
CMD ["mavlink-routerd", "-c", "/etc/mavlink-router/main.conf"]
