# On top of docker-compose.yml where no image registry can be reached (deploy/check-stack.sh):
#
#   docker compose -f docker-compose.yml -f deploy/compose.local.yml up -d --no-build
#
# Redis and nginx come from images built on the local Debian base with Debian's packages
# (deploy/redis, deploy/nginx), the service from the Dockerfile built on the same base; nothing is
# pulled.  Everything else (commands, healthchecks, the gateway's configuration) is the compose file's.
services:
  redis:
    image: ${DOWNWIND_REDIS_IMAGE:-downwind-redis:local}
    pull_policy: never
  queue:
    image: ${DOWNWIND_REDIS_IMAGE:-downwind-redis:local}
    pull_policy: never
  gateway:
    image: ${DOWNWIND_NGINX_IMAGE:-downwind-nginx:local}
    pull_policy: never
  api:
    pull_policy: never
  worker:
    pull_policy: never
