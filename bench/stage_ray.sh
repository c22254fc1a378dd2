#!/usr/bin/env bash
# Pack Ray for an offline GPU machine (Python 3.12, x86-64): ray and its dependencies, unpacked, without the parts a
# sweep never uses (Java jars, the dashboard's web client, RLlib, Serve, Data, Train, Tune, LLM), as one xz'd tar
# in .device/r/ray_site.tar.xz (~31 MB; ignored through .git/info/exclude). Takes ~2 minutes on 2 cores.
# On the GPU machine, after Warp's two calls, a third call carries ".device/r":
#   xz -dc .device/r/ray_site.tar.xz | tar -x -C /tmp/site     # then bash bench/gpu_peers.sh raysweep
set -euo pipefail
root=$(git rev-parse --show-toplevel)
cd "$root"
grep -qx '/.device/' .git/info/exclude 2>/dev/null || echo '/.device/' >> .git/info/exclude
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
python3 -m pip download -q --only-binary=:all: --python-version 3.12 --implementation cp \
  --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 \
  --platform manylinux1_x86_64 -d "$tmp/whl" "ray==${1:-$(python3 -c 'import importlib.metadata as m; print(m.version("ray"))' 2>/dev/null || echo 2.61.0)}"
mkdir "$tmp/x"
for w in "$tmp"/whl/*.whl; do unzip -q -o "$w" -d "$tmp/x"; done
rm -rf "$tmp"/x/ray/jars "$tmp"/x/ray/rllib "$tmp"/x/ray/serve "$tmp"/x/ray/llm "$tmp"/x/ray/data "$tmp"/x/ray/train \
  "$tmp"/x/ray/tune "$tmp"/x/ray/dashboard/client
mkdir -p .device/r
(cd "$tmp/x" && tar -cf - .) | xz -T0 -6 > .device/r/ray_site.tar.xz
ls -la .device/r
