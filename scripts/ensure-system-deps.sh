#!/usr/bin/env bash
# System packages the tests need beyond the venv: Debian's chromium for the dashboard tests,
# docker-compose (v1 client, to validate the compose file), and a
# running PostgreSQL on 127.0.0.1:5432 (the machine starts it; restart it if it stopped).
set -eu
if ! command -v chromium >/dev/null 2>&1; then
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium) >/dev/null 2>&1 \
    || echo "warning: could not install chromium; browser tests will be skipped" >&2
fi
if ! command -v docker-compose >/dev/null 2>&1; then  # validates docker/compose.yaml (no engine needed)
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq docker-compose) >/dev/null 2>&1 \
    || echo "warning: could not install docker-compose; the compose check will be skipped" >&2
fi
if command -v pg_isready >/dev/null 2>&1 && ! pg_isready -q -h 127.0.0.1 -p 5432; then
  pg_ctlcluster --skip-systemctl-redirect "$(ls /etc/postgresql)" main start || true
fi
