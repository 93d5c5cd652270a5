# MARLA image: learner and workers (one image, the command picks the role).
#   docker build -f deploy/container/Dockerfile -t marla .
#   docker run --rm marla marla-worker --learner tcp://LEARNER:5555 --curve-secret ... --server-public ...
# Stage 1 builds with exactly deploy/setup.sh (the same packages and commands as a Debian host);
# stage 2 keeps the runtime libraries only and runs as a non-root user.
FROM debian:12 AS build
RUN apt-get update -y && apt-get install -y --no-install-recommends ca-certificates && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
# No fuzz sub-build and no tests in the image: MARLA_BUILD_JOBS and the targets below.
RUN deploy/setup.sh && cmake --build build --target marla marla-learner marla-worker -j "$(nproc)"

FROM debian:12
RUN apt-get update -y && apt-get install -y --no-install-recommends \
      libtorch1.13 libopenblas0-openmp libzmq5 libprotobuf32 libspdlog1.10 libfmt9 \
    && rm -rf /var/lib/apt/lists/* \
    && groupadd --system --gid 999 marla \
    && useradd --system --uid 999 --gid 999 --create-home --home-dir /var/lib/marla --shell /usr/sbin/nologin marla
COPY --from=build /src/build/bin/marla /src/build/bin/marla-learner /src/build/bin/marla-worker /usr/local/bin/
COPY --from=build /src/deploy/configs /etc/marla/configs
USER 999:999
WORKDIR /var/lib/marla
EXPOSE 5555
ENTRYPOINT []
CMD ["marla", "--help"]
