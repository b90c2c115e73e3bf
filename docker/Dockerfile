# hbrb_server in a container. Build from the repository root:
#   docker build -f docker/Dockerfile -t hbrb .
#   docker run -p 50051:50051 -v hbrb-data:/var/lib/hbrb hbrb
# Stage 1 builds with the same dependency script as the README and trains the
# default vocabulary from opencv-doc's images; stage 2 holds only run-time
# packages, the two executables and that vocabulary.

FROM debian:12 AS build
COPY scripts/install_deps.sh /tmp/install_deps.sh
RUN /tmp/install_deps.sh && rm -rf /var/lib/apt/lists/*
COPY . /src
RUN cmake -S /src -B /build -G Ninja -DCMAKE_BUILD_TYPE=Release \
      -DHBRB_BUILD_TESTS=OFF -DHBRB_BUILD_BENCHMARKS=OFF \
 && cmake --build /build --target hbrb_server hbrb_client hbrb_train \
 && /src/scripts/make_default_vocab.sh /build /build/default_vocab.hbrb

FROM debian:12 AS runtime
# Run-time libraries only (the -dev packages of stage 1 pull these in).
RUN apt-get update -q \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
      libgrpc++1.51 libprotobuf32 libspdlog1.10 zlib1g libcpp-httplib0.11 \
      libopencv-core406 libopencv-imgproc406 libopencv-imgcodecs406 \
      libopencv-features2d406 libopencv-calib3d406 \
 && rm -rf /var/lib/apt/lists/*
RUN useradd --system --uid 10001 --home-dir /var/lib/hbrb --create-home hbrb
COPY --from=build /build/bin/hbrb_server /build/bin/hbrb_client /usr/local/bin/
COPY --from=build /build/default_vocab.hbrb /usr/local/share/hbrb/default_vocab.hbrb
USER hbrb
VOLUME /var/lib/hbrb
EXPOSE 50051
# Probes the standard grpc.health.v1 service.
HEALTHCHECK --interval=30s --timeout=5s --start-period=10s --retries=3 \
  CMD ["hbrb_client", "--server", "127.0.0.1:50051", "--deadline-ms", "3000", "health"]
# Listening on every interface: give --tls-cert/--tls-key and --tokens in
# production (the server warns otherwise).
ENTRYPOINT ["hbrb_server"]
CMD ["--vocab", "/usr/local/share/hbrb/default_vocab.hbrb", "--listen", "0.0.0.0:50051", \
     "--data-dir", "/var/lib/hbrb"]
