#!/usr/bin/env bash
# Stage warp-lang for the GPU machine in TWO parts instead of three (saves a call's
# start-up of device time): unpack the wheel, drop its examples and tests, pack the
# package as tar.xz (about 99 MB) and split it into the ignored folders .xa/ .xb/.
#   bash bench/stage_warp_xz.sh                 # from the project's root (takes ~3 min)
# Optionally compile the kernels here first: python bench/aot_cuda.py --out .wcache (35 s).
# On the device machine, two calls back to back:
#   1. carry [".xa"]: mkdir -p /tmp/keep && cp .xa/wpart00 /tmp/keep/
#   2. carry [".xb", ".wcache"]: cat /tmp/keep/wpart00 .xb/wpart01 > /tmp/w.tar.xz && mkdir -p /tmp/site &&
#      python3 -c "import lzma,tarfile; tarfile.open(fileobj=lzma.open('/tmp/w.tar.xz')).extractall('/tmp/site')" &&
#      bash bench/gpu_run.sh bench
#   3. (warm machine, no carry): bash bench/gpu_run.sh late
set -euo pipefail
VERSION=${WARP_VERSION:-1.19.0}
root=$(git rev-parse --show-toplevel)
cache=${WARP_WHEEL_CACHE:-/tmp/warp-wheel-$VERSION}
mkdir -p "$cache"
whl=$(ls "$cache"/warp_lang-"$VERSION"-*.whl 2>/dev/null | head -n1 || true)
if [ -z "$whl" ]; then
  python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
    --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 \
    -d "$cache" "warp-lang==$VERSION"
  whl=$(ls "$cache"/warp_lang-"$VERSION"-*.whl | head -n1)
fi
tmp=$(mktemp -d)
(cd "$tmp" && python3 -m zipfile -e "$whl" site && rm -rf site/warp/examples site/warp/tests)
tar -cf - -C "$tmp/site" . | xz -T0 -9 > "$tmp/warp_site.tar.xz"
cd "$root"
for d in .xa .xb; do
  grep -qxF "/$d/" .git/info/exclude 2>/dev/null || echo "/$d/" >> .git/info/exclude
  rm -rf "$d"; mkdir -p "$d"
done
split -b 49500000 -d "$tmp/warp_site.tar.xz" "$tmp/wpart"
mv "$tmp/wpart00" .xa/ ; mv "$tmp/wpart01" .xb/
rm -rf "$tmp"
echo "staged warp $VERSION as .xa/wpart00 + .xb/wpart01"
