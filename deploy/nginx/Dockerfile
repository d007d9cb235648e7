# nginx from Debian's package, for hosts that cannot pull the public nginx image:
#   docker build --build-arg BASE_IMAGE=downwind-local-base:bookworm -t downwind-nginx:local deploy/nginx
# Like the public image, it reads /etc/nginx/conf.d/*.conf (the compose file's gateway configuration
# goes there), logs to the container's output and stays in the foreground; wget serves the healthcheck.
ARG BASE_IMAGE=debian:bookworm-slim
FROM ${BASE_IMAGE}
RUN apt-get update \
    && apt-get install -y --no-install-recommends nginx=1.22.* wget=1.21.* \
    && rm -rf /var/lib/apt/lists/* /etc/nginx/sites-enabled/default \
    && ln -sf /dev/stdout /var/log/nginx/access.log \
    && ln -sf /dev/stderr /var/log/nginx/error.log
EXPOSE 8080
STOPSIGNAL SIGQUIT
CMD ["nginx", "-g", "daemon off;"]
