#!/usr/bin/env bash
# Run a bench script on a lent device machine's CPU cores (16 there) with the staged Warp copy: the CUDA part from
# ../shared/device/stage-warp.sh plus its CPU compiler (warp-clang.so, xz'd into .device/c, which that script
# leaves out). Call 1 copies .device/a and .device/c to /tmp/wp; call 2 (carry .device/b) runs:
#   bash bench/device_cpu_pool.sh python bench/twin_table.py --variant default --workers 15 --out "$OUT/tables"
set -euo pipefail
if [ ! -d /tmp/site/warp ]; then
  mkdir -p /tmp/site
  cat /tmp/wp/warp.part.aa .device/b/warp.part.ab | xz -d | tar -x -C /tmp/site
  xz -dc /tmp/wp/warp-clang.so.xz > /tmp/site/warp/bin/warp-clang.so
fi
export PYTHONPATH=/tmp/site:$PWD OMP_NUM_THREADS=1
python - <<'PY'
import time, warp as wp
t = time.time()
wp.init()
import numpy as np
from warpgait import standard_human
from warpgait.engine import Engine, SimOptions
from warpgait.loss import DeviceLoss, LossConfig, Target
from warpgait.walks import canonical_walk, walk_initial_state
m = standard_human(1.75, 70.0); c = canonical_walk()
q0, v0 = walk_initial_state(m, c, options=SimOptions(dt=1 / 1200))
e = Engine(m, SimOptions(dt=1 / 1200), controller=c, device="cpu"); e.reset(q0, v0)
d = e.simulate_on_device(0.5, 1 / 24); t0 = Target.from_recording(e.to_recording(d, 1 / 24))
for cfg in (LossConfig(), LossConfig.report()):
    DeviceLoss(e, [t0], cfg, 1 / 24)(d)
print(f"warp {wp.__version__}: CPU kernels compiled in {time.time() - t:.0f} s", flush=True)
PY
exec "$@"
