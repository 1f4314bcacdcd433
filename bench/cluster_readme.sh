#!/usr/bin/env bash
# The README's cluster commands on one machine: a scheduler and two workers on
# localhost, a batch and a one-file encode/decode over them, each checked
# byte for byte against the same commands run locally.
#   bash bench/cluster_readme.sh            (from the repository root)
set -euo pipefail
REPO=$(cd "$(dirname "$0")/.." && pwd)
WORK=$(mktemp -d)
PORT=${PORT:-8786}
HOST=127.0.0.1
cleanup() {
    [ -n "${WORKER:-}" ] && kill "$WORKER" 2>/dev/null || true
    [ -n "${SCHED:-}" ] && kill "$SCHED" 2>/dev/null || true
    wait 2>/dev/null || true
    rm -rf "$WORK"
}
trap cleanup EXIT

cd "$WORK"
mkdir scans
for m in spot suzanne fandisk cheburashka; do
    python -c "import spectralc, sys; m = spectralc.read(sys.argv[1]); spectralc.write(sys.argv[2], m.vertices, m.faces)" \
        "$REPO/sample_meshes/$m.obj" "scans/$m.ply"
done
cp scans/fandisk.ply huge.ply

dask scheduler --port "$PORT" --dashboard-address :0 > scheduler.log 2>&1 & SCHED=$!
# Started from another directory: the workers find the files through the client's paths.
(cd / && exec dask worker "tcp://$HOST:$PORT" --nthreads 1 --nworkers auto) > worker.log 2>&1 & WORKER=$!

spectralc encode scans/*.ply -d out/ --scheduler "tcp://$HOST:$PORT"
spectralc encode huge.ply -o huge.spc --scheduler "tcp://$HOST:$PORT"
spectralc decode huge.spc -o huge_decoded.ply --scheduler "tcp://$HOST:$PORT"

spectralc encode scans/*.ply -d local/ -q
spectralc encode huge.ply -o local_huge.spc -q
spectralc decode local_huge.spc -o local_huge_decoded.ply -q
for f in local/*.spc; do cmp "$f" "out/$(basename "$f")"; done
cmp huge.spc local_huge.spc
cmp huge_decoded.ply local_huge_decoded.ply
echo "cluster_readme: $(ls out | wc -l) batch files, huge.spc and huge_decoded.ply byte-identical to the local run"
