#!/usr/bin/env bash
# Three transits as an async job: submit (202 + Location), poll GET /v1/jobs/{id} until it is
# done, failed or cancelled, print the job with its result.  The blocked item fails alone.
#   DOWNWIND_URL=... ./batch-job.sh TERRAIN_ID
set -euo pipefail
source "$(dirname "$0")/_common.sh"
TERRAIN_ID="${1:?usage: $0 TERRAIN_ID}"
JOB=$(sed "s/TERRAIN_ID/$TERRAIN_ID/" "$HERE/batch.json" |
    "${CURL[@]}" -X POST "$DOWNWIND_URL/v1/plans/batch" -H "Content-Type: application/json" --data-binary @-)
JOB_ID=$(printf '%s' "$JOB" | sed -n 's/.*"job_id":"\([^"]*\)".*/\1/p')
for _ in $(seq 1 600); do
    STATE=$("${CURL[@]}" "$DOWNWIND_URL/v1/jobs/$JOB_ID")
    case "$STATE" in
        *'"state":"done"'* | *'"state":"failed"'* | *'"state":"cancelled"'*) printf '%s\n' "$STATE"; exit 0 ;;
    esac
    sleep 0.2
done
echo "job $JOB_ID still not finished after 120 s" >&2
exit 1
