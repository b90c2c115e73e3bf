#!/bin/sh
# The image's health check: asks the grpc.health.v1 service of the hbrb_server in this
# container through hbrb_client, over TLS when the environment says the server speaks it.
#
#   HBRB_HEALTH_SERVER     address to ask (default 127.0.0.1:50051, the default command's port)
#   HBRB_HEALTH_DEADLINE_MS deadline of the call (default 3000)
#   HBRB_TLS_CA            PEM CA that signed the server's certificate (a self-signed server
#                          certificate is its own CA: give the --tls-cert file itself)
#   HBRB_TLS_SERVER_NAME   name to verify in the server's certificate, when 127.0.0.1 is not one
#                          of its names
#   HBRB_TLS_CLIENT_CERT, HBRB_TLS_CLIENT_KEY
#                          client certificate and key, when the server requires them
#                          (--tls-client-ca)
#   HBRB_TLS               set to 1 for TLS with gRPC's default roots (no HBRB_TLS_CA)
# Without any HBRB_TLS* variable the call is plaintext. Exit 0 when the server reports SERVING.
set -eu

set -- --server "${HBRB_HEALTH_SERVER:-127.0.0.1:50051}" \
  --deadline-ms "${HBRB_HEALTH_DEADLINE_MS:-3000}" --max-attempts 1
tls=0
if [ -n "${HBRB_TLS_CA:-}" ]; then
  set -- "$@" --tls-ca "${HBRB_TLS_CA}"
  tls=1
fi
if [ -n "${HBRB_TLS_CLIENT_CERT:-}" ] || [ -n "${HBRB_TLS_CLIENT_KEY:-}" ]; then
  if [ -z "${HBRB_TLS_CLIENT_CERT:-}" ] || [ -z "${HBRB_TLS_CLIENT_KEY:-}" ]; then
    echo "hbrb_healthcheck: HBRB_TLS_CLIENT_CERT and HBRB_TLS_CLIENT_KEY go together" >&2
    exit 2
  fi
  set -- "$@" --tls-cert "${HBRB_TLS_CLIENT_CERT}" --tls-key "${HBRB_TLS_CLIENT_KEY}"
  tls=1
fi
if [ -n "${HBRB_TLS_SERVER_NAME:-}" ]; then
  set -- "$@" --tls-server-name "${HBRB_TLS_SERVER_NAME}"
  tls=1
fi
case "${HBRB_TLS:-}" in
  "" | 0) ;;
  1) tls=1 ;;
  *)
    echo "hbrb_healthcheck: HBRB_TLS is '${HBRB_TLS}'; give 1 (TLS) or 0 (plaintext)" >&2
    exit 2
    ;;
esac
if [ "${tls}" = 1 ]; then
  set -- "$@" --tls
fi
exec hbrb_client "$@" health
