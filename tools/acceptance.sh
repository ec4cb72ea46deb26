#!/usr/bin/env bash
# The reliability acceptance: 10 consecutive `make test` runs from a fresh clone (even runs
# beside a busy-loop process), then the DDS tests alone 20 more times (even runs busy). Results go to
# WORKDIR/summary.txt, logs and pytest basetemps (node logs) beside it.
# Usage: tools/acceptance.sh [WORKDIR] (default /tmp/accept); about 1 h 45 min at
# 5-6 min a full run. FULL_RUNS and DDS_RUNS change the counts (10, 20); BUSY=all puts
# a busy core beside every run (DDS_RUNS=5 FULL_RUNS=0 BUSY=all: about 15 min).
# Each log keeps pytest's summary of failed tests (-rfE).
set -u
repo="$(cd "$(dirname "$0")/.." && pwd)"
work="${1:-/tmp/accept}"
mkdir -p "$work" && cd "$work"
rm -rf clone && git clone -q "$repo" clone && cd clone
git log --oneline | head -1 > ../commit.txt
make setup > ../setup.log 2>&1 || { echo "setup failed (setup.log)" >> ../summary.txt; exit 1; }
busy_for() {  # a busy core on even runs; its PID (output detached, or $(...) would wait)
  if [ "${BUSY:-even}" = all ] || [ $(($1 % 2)) -eq 0 ]; then python3 -c 'while True: pass' >/dev/null 2>&1 & echo $!; fi
}
for i in $(seq 1 "${FULL_RUNS:-10}"); do
  busy=$(busy_for "$i")
  start=$(date +%s)
  PYTEST_ADDOPTS="-rfE --basetemp=$work/bt_full_$i" make test > "../full_$i.log" 2>&1; rc=$?
  [ -n "$busy" ] && kill "$busy"
  echo "full $i busy=${busy:+yes} rc=$rc $(($(date +%s) - start))s" \
       "$(grep -E 'passed|failed' "../full_$i.log" | tail -1)" >> ../summary.txt
done
for i in $(seq 1 "${DDS_RUNS:-20}"); do
  busy=$(busy_for "$i")
  start=$(date +%s)
  .venv/bin/python -m pytest -q -rfE -p no:cacheprovider --basetemp="$work/bt_dds_$i" \
    test/test_ros_suite.py test/test_reliability.py test/test_bringup.py \
    test/test_interfaces.py test/test_node_startup.py > "../dds_$i.log" 2>&1
  rc=$?
  [ -n "$busy" ] && kill "$busy"
  echo "dds $i busy=${busy:+yes} rc=$rc $(($(date +%s) - start))s $(tail -1 "../dds_$i.log")" \
       >> ../summary.txt
done
echo done >> ../summary.txt
