# meshattn-server image: Debian bookworm, built from source in a builder stage, runtime libraries
# only in the final stage. Build (no Docker engine needed; see deploy/README.md):
#   podman build --isolation=chroot -f deploy/Dockerfile -t localhost/meshattn:dev .
ARG BASE=debian:bookworm-slim

FROM ${BASE} AS build
# The same package list the host build uses (scripts/install-deps), without the test suite's.
COPY scripts/install-deps /usr/local/sbin/meshattn-install-deps
RUN meshattn-install-deps --build-only && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
RUN cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release -DMESHATTN_BUILD_TESTS=OFF \
    && cmake --build build --target meshattn-server meshattn-worker meshattn meshattn-model

FROM ${BASE}
RUN apt-get update && apt-get install -y --no-install-recommends \
      libtorch1.13 libdnnl2 libgrpc++1.51 libprotobuf32 libopenmesh1 libcholmod3 libopenblas0-openmp \
      libprometheus-cpp-core1.0 libabsl20220623 libssl3 libpqxx-6.4 libpq5 libtinygltf2d \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --system --uid 10001 --home /var/lib/meshattn meshattn \
    && mkdir -p /var/lib/meshattn /etc/meshattn && chown meshattn /var/lib/meshattn
COPY --from=build /src/build/bin/meshattn-server /src/build/bin/meshattn-worker /src/build/bin/meshattn \
     /src/build/bin/meshattn-model /usr/local/bin/
COPY --from=build /src/models /opt/meshattn/models
COPY deploy/k8s/server.json /etc/meshattn/server.json
USER meshattn
VOLUME /var/lib/meshattn
EXPOSE 50051 9464
# Probes use the gRPC health service (NOT_SERVING until the models are loaded).
HEALTHCHECK --interval=10s --timeout=3s --start-period=30s CMD ["/usr/local/bin/meshattn", "--server", "127.0.0.1:50051", "--timeout", "2", "health"]
STOPSIGNAL SIGTERM
ENTRYPOINT ["/usr/local/bin/meshattn-server", "--config", "/etc/meshattn/server.json"]
