# hbrb_server in a container. Build from the repository root (.dockerignore keeps build trees,
# databases and .git out of the context):
#   docker build -f docker/Dockerfile -t hbrb .
#   podman build --format docker -f docker/Dockerfile -t hbrb .   (docker format keeps HEALTHCHECK)
#   docker run -p 50051:50051 -v hbrb-data:/var/lib/hbrb hbrb
# Stage 1 builds with the same dependency script as the README and trains the default
# vocabulary from opencv-doc's images; stage 2 holds only run-time libraries, the server, the
# client, the tools hbrb_train, hbrb_convert and hbrb_inspect, the health check and that
# vocabulary (no compilers, test frameworks, nginx or Python).
# scripts/container_test.sh builds this file with podman and runs the result.

FROM debian:12 AS build
COPY scripts/install_deps.sh /tmp/install_deps.sh
RUN /tmp/install_deps.sh && rm -rf /var/lib/apt/lists/*
COPY . /src
# Parallel compile jobs (default: every core).
ARG HBRB_BUILD_JOBS=
RUN cmake -S /src -B /build -G Ninja -DCMAKE_BUILD_TYPE=Release \
      -DHBRB_BUILD_TESTS=OFF -DHBRB_BUILD_BENCHMARKS=OFF \
 && cmake --build /build --parallel "${HBRB_BUILD_JOBS:-$(nproc)}" \
      --target hbrb_server hbrb_client hbrb_train hbrb_convert hbrb_inspect \
 && /src/scripts/make_default_vocab.sh /build /build/default_vocab.hbrb \
 && chmod 0644 /build/default_vocab.hbrb \
 && strip --strip-unneeded /build/bin/hbrb_server /build/bin/hbrb_client \
      /build/bin/hbrb_train /build/bin/hbrb_convert /build/bin/hbrb_inspect

FROM debian:12 AS runtime
# The shared libraries the five programs need (readelf -d: NEEDED), by Debian package.
RUN apt-get update -q \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
      libgrpc++1.51 libgrpc29 libprotobuf32 libabsl20220623 libspdlog1.10 libfmt9 \
      libcpp-httplib0.11 libssl3 zlib1g \
      libopencv-core406 libopencv-imgproc406 libopencv-imgcodecs406 \
      libopencv-features2d406 libopencv-calib3d406 \
 && rm -rf /var/lib/apt/lists/* /var/cache/apt/archives/*.deb
# The data directory is the user's home, created empty (no shell profiles among the databases).
RUN groupadd --gid 10001 hbrb \
 && useradd --uid 10001 --gid 10001 --home-dir /var/lib/hbrb --no-create-home \
      --shell /usr/sbin/nologin hbrb \
 && install -d -o hbrb -g hbrb -m 0700 /var/lib/hbrb
COPY --from=build /build/bin/hbrb_server /build/bin/hbrb_client /build/bin/hbrb_train \
     /build/bin/hbrb_convert /build/bin/hbrb_inspect /usr/local/bin/
COPY --from=build /build/default_vocab.hbrb /usr/local/share/hbrb/default_vocab.hbrb
# Mode 0755 from the repository.
COPY docker/healthcheck.sh /usr/local/bin/hbrb_healthcheck
USER hbrb
WORKDIR /var/lib/hbrb
VOLUME /var/lib/hbrb
EXPOSE 50051
# grpc.health.v1 through hbrb_client. A server on TLS: set HBRB_TLS_CA (and
# HBRB_TLS_SERVER_NAME, HBRB_TLS_CLIENT_CERT/KEY for mTLS) in the container's environment;
# another port: HBRB_HEALTH_SERVER=127.0.0.1:PORT. See docker/healthcheck.sh.
HEALTHCHECK --interval=30s --timeout=5s --start-period=10s --retries=3 \
  CMD ["hbrb_healthcheck"]
# Listening on every interface: give --tls-cert/--tls-key and --tokens in
# production (the server warns otherwise).
ENTRYPOINT ["hbrb_server"]
CMD ["--vocab", "/usr/local/share/hbrb/default_vocab.hbrb", "--listen", "0.0.0.0:50051", \
     "--data-dir", "/var/lib/hbrb"]
