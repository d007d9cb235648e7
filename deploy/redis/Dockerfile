# Redis from Debian's package, for hosts that cannot pull the public redis image:
#   docker build --build-arg BASE_IMAGE=downwind-local-base:bookworm -t downwind-redis:local deploy/redis
# It answers the compose file's `command: ["redis-server", ...]` as the public image does.
ARG BASE_IMAGE=debian:bookworm-slim
FROM ${BASE_IMAGE}
RUN apt-get update \
    && apt-get install -y --no-install-recommends redis-server=5:7.0.* \
    && rm -rf /var/lib/apt/lists/* \
    && install -d -o redis -g redis /data
COPY entrypoint.sh /usr/local/bin/redis-entrypoint
USER redis
WORKDIR /data
EXPOSE 6379
ENTRYPOINT ["/usr/local/bin/redis-entrypoint"]
CMD ["redis-server"]
