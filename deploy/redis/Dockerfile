# Redis from Debian's package, for hosts that cannot pull the public redis image:
#   docker build --build-arg BASE_IMAGE=downwind-local-base:bookworm -t downwind-redis:local deploy/redis
# It answers the compose file's `command: ["redis-server", ...]` as the public image does, and writes
# to /data (the broker's volume) as uid 999, as the public image does.
ARG BASE_IMAGE=debian:bookworm-slim
FROM ${BASE_IMAGE}
# The user first, with the public image's ids: the package's postinst keeps an existing redis user.
RUN groupadd --system --gid 999 redis \
    && useradd --system --uid 999 --gid redis --home-dir /var/lib/redis --shell /usr/sbin/nologin redis \
    && apt-get update \
    && apt-get install -y --no-install-recommends redis-server=5:7.0.* \
    && rm -rf /var/lib/apt/lists/* \
    && install -d -o redis -g redis /data
COPY entrypoint.sh /usr/local/bin/redis-entrypoint
USER 999:999
WORKDIR /data
EXPOSE 6379
ENTRYPOINT ["/usr/local/bin/redis-entrypoint"]
CMD ["redis-server"]
