#!/usr/bin/env bash
# `aimmcal study --preset paper-noise --runs 24` from the command line: --workers 1 and --workers 2 in 3
# interleaved rounds, then 2 rounds on a `dask scheduler` + `dask worker --nworkers 2` pair that this script
# starts on 127.0.0.1 and stops (by their pids) at the end; prints whether every run is identical across all
# of them (all keys but seconds / cpu_seconds) and the times. Not a benchmark module (run_all skips it).
# Usage: bash bench/study_cli.sh   (BIN=path/to/venv/bin and OUT=folder to override the defaults)
set -u
cd "$(dirname "$0")/.."
export PYTHONPATH=$PWD/src
BIN=${BIN:-.venv/bin}
A=$BIN/aimmcal
D=$BIN/dask
OUT=${OUT:-$(mktemp -d)}
echo "start: $(uptime)"
for round in 1 2 3; do
  for w in 1 2; do
    /usr/bin/time -f "round $round workers $w: %e s elapsed (whole command)" $A study --preset paper-noise --runs 24 --workers $w --no-db --json $OUT/w${w}_r$round.json > /dev/null 2> $OUT/err_w${w}_r$round.txt
    tail -1 $OUT/err_w${w}_r$round.txt
  done
done
PORT=$($BIN/python -c "import socket; s=socket.socket(); s.bind(('127.0.0.1',0)); print(s.getsockname()[1])")
$D scheduler --host 127.0.0.1 --port $PORT --dashboard-address 127.0.0.1:0 > $OUT/sched.log 2>&1 &
SP=$!
sleep 2
OPENBLAS_NUM_THREADS=1 $D worker tcp://127.0.0.1:$PORT --nworkers 2 --nthreads 1 --host 127.0.0.1 --dashboard-address 127.0.0.1:0 > $OUT/worker.log 2>&1 &
WP=$!
sleep 6
for round in 1 2; do
/usr/bin/time -f "dask round $round: %e s elapsed (whole command)" $A study --preset paper-noise --runs 24 --scheduler tcp://127.0.0.1:$PORT --no-db --json $OUT/dask_r$round.json > /dev/null 2> $OUT/err_dask_r$round.txt
tail -1 $OUT/err_dask_r$round.txt
done
kill $WP; sleep 3; kill $SP; wait $WP $SP 2>/dev/null
echo "end: $(uptime)"
OUT=$OUT $BIN/python - <<'PY'
import glob, json, os, statistics
def comp(d): return [{k: v for k, v in r.items() if k not in ("seconds", "cpu_seconds")} for r in d["runs"]]
docs = {f.split("/")[-1][:-5]: json.load(open(f)) for f in sorted(glob.glob(os.environ["OUT"] + "/*.json"))}
ref = comp(docs["w1_r1"])
print("identical per-run results:", {k: comp(d) == ref for k, d in docs.items()})
for k, d in docs.items():
    print(f"{k}: engine {d['engine']}, workers {d['workers']}, wall {d['wall_seconds']:.2f} s, start-up {d['startup_seconds']:.2f} s, computing {d['compute_seconds']:.2f} s, runs' own {d['run_seconds_total']:.2f} s wall, {d['run_cpu_seconds_total']:.2f} s CPU")
w1 = [docs[f"w1_r{r}"]["wall_seconds"] for r in (1, 2, 3)]; w2 = [docs[f"w2_r{r}"]["wall_seconds"] for r in (1, 2, 3)]
print("wall ratio 1/2 workers: per round", [round(a / b, 2) for a, b in zip(w1, w2)], "median", round(statistics.median(w1) / statistics.median(w2), 2), "best", round(min(w1) / min(w2), 2))
PY
