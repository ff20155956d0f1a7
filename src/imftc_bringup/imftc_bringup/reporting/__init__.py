"""The comparison report by concern: decode (bag -> run), metrics (one run), verdicts
(comparing runs), writers (md/csv/json), figures. The command line and the public API are
imftc_bringup/report.py (``python -m imftc_bringup.report``, scripts/report.sh)."""
