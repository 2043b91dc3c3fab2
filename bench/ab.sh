#!/usr/bin/env bash
# Old code against new, alternated in one sitting, with the bare tick before each round:
#   bash bench/ab.sh REV [ROUNDS] [SCENARIO]      (AB_ARGS="...": more `tasknet up` arguments for both, e.g. faults)
# REV is checked out in a temporary worktree, its hot path compiled there (tasknet/native.py), and run
# with this tree's .venv.  Each round runs the best skeleton (../shared/tools/tick_skeleton.py, router +
# FIFO, Zenoh's work handed over as the cluster ships it), then `tasknet up SCENARIO --no-rerun` from REV
# and from this tree, in alternating order (whichever runs first in a round tends to gain a few ticks/s).
# Default scenario: the paper's with stages 400/400/400.  Each line: ticks/s, CPU ms a tick (the whole
# `tasknet up` over the run's ticks) and the ratio to that round's skeleton.  Compare ratios, not figures.
set -euo pipefail
cd "$(dirname "$0")/.."
rev=${1:?usage: bench/ab.sh REV [ROUNDS] [SCENARIO]}
rounds=${2:-2}
here="$PWD"
py="$here/.venv/bin/python"
tmp=$(mktemp -d)
trap 'git worktree remove --force "$tmp/old" >/dev/null 2>&1 || true; rm -rf "$tmp"' EXIT
git worktree add -f -q "$tmp/old" "$rev"
ln -s "$here/.venv" "$tmp/old/.venv"
scenario=${3:-$tmp/paper-1200.toml}
sed 's/^stage_lengths = .*/stage_lengths = [400, 400, 400]/' scenarios/paper.toml > "$tmp/paper-1200.toml"
(cd "$tmp/old" && PYTHONPATH="$tmp/old" TASKNET_NATIVE_DIR="$tmp/old/build/native" "$py" -m tasknet.build_native)
export ZENOH_RUNTIME="(rx:(handover:app),acc:(handover:app),net:(handover:app))"
skeleton() {
  "$py" ../shared/tools/tick_skeleton.py --scenario "$scenario" --handler fifo --ticks 1000 | tail -1 |
    "$py" -c "import json, sys; print(json.load(sys.stdin)['ticks_per_s'])"
}
up() {   # DIR [ENV...]: ticks/s and CPU ms a tick of one run
  local dir=$1; shift
  # shellcheck disable=SC2086
  (cd "$dir" && env "$@" /usr/bin/time -f "CPU %U %S" "$py" -m tasknet.deploy up "$scenario" --no-rerun ${AB_ARGS:-} \
      --out "$tmp/run" 2>&1 | "$py" -c "
import re, sys
text = sys.stdin.read()
m = re.search(r'(\d+) ticks in .*\((\d+) ticks/s steady', text)
cpu = re.search(r'CPU ([\d.]+) ([\d.]+)', text)
print(m.group(2), round((float(cpu.group(1)) + float(cpu.group(2))) / int(m.group(1)) * 1000, 1))")
}
old() { up "$tmp/old" PYTHONPATH="$tmp/old" TASKNET_NATIVE_DIR="$tmp/old/build/native"; }
new() { up "$here" TASKNET_AB=new; }
for r in $(seq "$rounds"); do
  sk=$(skeleton)
  if [ $((r % 2)) -eq 1 ]; then a=$(old); b=$(new); else b=$(new); a=$(old); fi
  "$py" -c "
import sys
sk, (a, ca), (b, cb) = float(sys.argv[1]), sys.argv[2].split(), sys.argv[3].split()
print(f'round {sys.argv[4]}: skeleton {sk} ticks/s | old {a} ticks/s, {ca} ms a tick, {float(a) / sk:.2f} '
      f'| new {b} ticks/s, {cb} ms a tick, {float(b) / sk:.2f}')" "$sk" "$a" "$b" "$r"
done
