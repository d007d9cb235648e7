#!/usr/bin/env bash
# A 4 x 4 transit matrix (flight time, distance energy, track length) in the paper's changing wind,
# objective time: one search from each source settles every destination.
#   DOWNWIND_URL=... ./matrix.sh TERRAIN_ID
set -euo pipefail
source "$(dirname "$0")/_common.sh"
TERRAIN_ID="${1:?usage: $0 TERRAIN_ID}"
sed "s/TERRAIN_ID/$TERRAIN_ID/" "$HERE/matrix.json" |
    "${CURL[@]}" -X POST "$DOWNWIND_URL/v1/matrix" -H "Content-Type: application/json" --data-binary @-
echo
