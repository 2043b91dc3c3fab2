#!/usr/bin/env bash
# Old code against new, alternated in one sitting, with the bare tick between them:
#   bash bench/ab.sh REV [ROUNDS]
# REV is checked out in a temporary worktree and run with this tree's .venv; each round prints the
# skeleton (../shared/tools/tick_skeleton.py, router + FIFO), then `tasknet up` of the paper scenario
# (REV as `python -m deploy`, this tree as `python -m tasknet.deploy`: the package moved in issue 13)
# (stages 400/400/400, no recording) from REV and from this tree.  Compare the ratios, not the figures.
set -euo pipefail
cd "$(dirname "$0")/.."
rev=${1:?usage: bench/ab.sh REV [ROUNDS]}
rounds=${2:-2}
py="$PWD/.venv/bin/python"
tmp=$(mktemp -d)
trap 'git worktree remove --force "$tmp/old" >/dev/null 2>&1 || true; rm -rf "$tmp"' EXIT
git worktree add -f -q "$tmp/old" "$rev"
sed 's/^stage_lengths = .*/stage_lengths = [400, 400, 400]/' scenarios/paper.toml > "$tmp/paper-1200.toml"
skeleton() { "$py" ../shared/tools/tick_skeleton.py --scenario scenarios/paper.toml --handler fifo --ticks 1000 | tail -1; }
for _ in $(seq "$rounds"); do
  echo "skeleton: $(skeleton)"
  echo "old: $(cd "$tmp/old" && "$py" -m deploy up "$tmp/paper-1200.toml" --no-rerun --out "$tmp/old-run" 2>&1 | grep 'ticks in')"
  echo "new: $("$py" -m tasknet.deploy up "$tmp/paper-1200.toml" --no-rerun --out "$tmp/new-run" 2>&1 | grep 'ticks in')"
done
echo "skeleton: $(skeleton)"
