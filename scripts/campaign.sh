#!/usr/bin/env bash
# A campaign: LO-FTC against EKF-FTC over many conditions, on Dask (imftc_bringup/campaign.py).
#   scripts/campaign.sh --spec ros_ws/campaigns/robustness.yaml --out DIR [--workers N]
#                       [--scheduler tcp://HOST:8786] [--keep-bags]
# Writes DIR/results.parquet (one row per run) and DIR/report/report.md; rerun with the same
# --out to finish a campaign that was stopped (finished runs are not redone).
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/scripts/env.sh" || exit 1
exec python -m imftc_bringup.campaign "$@"
