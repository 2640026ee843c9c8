#!/usr/bin/env bash
# Packs everything a run on a bare GPU machine needs (no Rust, no apt, no network, no Vulkan loader
# there) into one folder, by default gpu-kit/ (ignored by git): the stripped release `siroh`, the
# stripped GPU test executables, the Vulkan loader and validation-layer .debs (amd64), the real scenes
# the run and the tests read (xz), their manifests, and the runner (scripts/gpu-run.sh as run.sh).
# Usage:  scripts/gpu-pack.sh [KIT_DIR]      (make gpu-pack)
# Needs here: cargo, apt-get (download only; no root needed for that), xz, strip, python3, and the
# scenes under $SIROH_SCENE_DIR (default ../shared/scenes).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
KIT=${1:-${GPU_KIT:-gpu-kit}}
CARGO=${CARGO:-cargo}
SCENE_DIR=${SIROH_SCENE_DIR:-$ROOT/../shared/scenes}
LIMIT_MIB=60
# The GPU tests (they open a Vulkan device); the lib's unit tests contribute their gpu:: ones.
GPU_TESTS=(gpu_runtime gpu_trace gpu_agreement hard_cases self_intersection cli_info cli_gpu)
SCENES=(sibenik conference sponza cornell-box)   # sponza and cornell-box: tests/cli_gpu.rs reads them
DEBS=(libvulkan1 vulkan-validationlayers)
FALLBACK_DEBS=(libstdc++6 libgcc-s1)             # the layer's own needs, used only where missing there

for tool in "$CARGO" apt-get xz strip python3 sha256sum; do
  command -v "$tool" >/dev/null 2>&1 || { echo "gpu-pack: $tool not found" >&2; exit 1; }
done
[ -f "$SCENE_DIR/sibenik/sibenik.obj" ] || { echo "gpu-pack: no scenes at $SCENE_DIR (set SIROH_SCENE_DIR)" >&2; exit 1; }
[ "$(uname -m)" = x86_64 ] || { echo "gpu-pack: this machine is $(uname -m); the GPU machines are x86-64" >&2; exit 1; }

say() { echo "gpu-pack: $*"; }

# 1. Build: one cargo call builds the test executables and the release binary (the integration tests
#    need it, so cargo builds it in the same profile, with the features the tests unify, and puts it at
#    the path baked into them; a separate `cargo build --release` would build it a second time with
#    other features). The JSON names every executable.
#    GPU_PACK_BUILD=0 skips cargo and repacks the last build (e.g. after editing only the runner).
targs=(); for t in "${GPU_TESTS[@]}"; do targs+=(--test "$t"); done
if [ "${GPU_PACK_BUILD:-1}" = 0 ] && [ -s target/gpu-pack-build.json ]; then
  say "GPU_PACK_BUILD=0: repacking the last build (target/gpu-pack-build.json), not building"
else
  say "building (cargo test --release --no-run)"
  "$CARGO" test --release --no-run --lib "${targs[@]}" --message-format=json >target/gpu-pack-build.json
fi
TARGET_DIR=$("$CARGO" metadata --format-version 1 --no-deps | python3 -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])')

rm -rf "$KIT.tmp"
mkdir -p "$KIT.tmp"/{bin,tests,debs/fallback,scenes/manifests}

strip --strip-all -o "$KIT.tmp/bin/siroh" "$TARGET_DIR/release/siroh"
python3 - target/gpu-pack-build.json "${GPU_TESTS[@]}" >target/gpu-pack-tests.txt <<'EOF'
import json, sys
build_json, wanted = sys.argv[1], sys.argv[2:]
found = {}
for line in open(build_json):
    try:
        m = json.loads(line)
    except ValueError:
        continue
    if m.get("reason") != "compiler-artifact" or not m.get("executable") or not m["profile"].get("test"):
        continue
    t = m["target"]
    name = "unit_gpu" if "lib" in t["kind"] else t["name"]
    if name == "unit_gpu" or name in wanted:
        found[name] = m["executable"]
missing = [w for w in wanted + ["unit_gpu"] if w not in found]
if missing:
    sys.exit("gpu-pack: no test executable for " + ", ".join(missing))
for name, exe in sorted(found.items()):
    print(name, exe)
EOF
while read -r name exe; do
  strip --strip-all -o "$KIT.tmp/tests/$name" "$exe"
done <target/gpu-pack-tests.txt
say "test executables: $(cut -d' ' -f1 target/gpu-pack-tests.txt | tr '\n' ' ')"

# The cli tests run the binary at the path cargo baked in (env!("CARGO_BIN_EXE_siroh")); check it is
# the one we think and tell the runner, which links the kit's siroh there on the GPU machine.
BAKED_BIN=$TARGET_DIR/release/siroh
grep -q -a -F "$BAKED_BIN" "$KIT.tmp/tests/cli_gpu" || { echo "gpu-pack: $BAKED_BIN is not the CARGO_BIN_EXE_siroh in cli_gpu" >&2; exit 1; }
printf 'BAKED_BIN=%q\n' "$BAKED_BIN" >"$KIT.tmp/kit.env"
# The test executables xz-compressed (about a quarter of their size: the kit stays under its limit);
# the runner decompresses them into its scratch folder.
say "compressing the test executables"
xz -T2 -6 "$KIT.tmp"/tests/*

# 2. The .debs (amd64), from the package cache when there, else apt-get download.
fetch_deb() { # package dest-dir
  local pkg=$1 dest=$2 v f
  v=$(apt-cache policy "$pkg" | awk '/Candidate:/ {print $2}')
  f=$(ls /var/cache/apt/archives/"${pkg}"_"${v//:/%3a}"_amd64.deb 2>/dev/null | head -1 || true)
  if [ -n "$f" ]; then cp "$f" "$dest/"; return; fi
  (cd "$dest" && apt-get -q -o APT::Architecture=amd64 download "$pkg:amd64" 2>&1 | grep -v '^W: Download is performed unsandboxed' || true)
  ls "$dest/${pkg}_"*_amd64.deb >/dev/null 2>&1 || { echo "gpu-pack: could not get $pkg" >&2; exit 1; }
}
for p in "${DEBS[@]}"; do fetch_deb "$p" "$KIT.tmp/debs"; done
for p in "${FALLBACK_DEBS[@]}"; do fetch_deb "$p" "$KIT.tmp/debs/fallback"; done
say "debs: $(cd "$KIT.tmp/debs" && ls *.deb fallback/*.deb | tr '\n' ' ')"

# 3. Scenes: meshes xz-compressed (reused from the previous kit when the source is unchanged).
for s in "${SCENES[@]}"; do
  mkdir -p "$KIT.tmp/scenes/$s"
  for f in "$SCENE_DIR/$s"/*; do
    b=$(basename "$f")
    case "$b" in
      *.obj)
        if [ -f "$KIT/scenes/$s/$b.xz" ] && [ "$KIT/scenes/$s/$b.xz" -nt "$f" ]; then cp -p "$KIT/scenes/$s/$b.xz" "$KIT.tmp/scenes/$s/"
        else say "compressing $s/$b"; xz -T2 -9 -c "$f" >"$KIT.tmp/scenes/$s/$b.xz"; fi ;;
      *) cp "$f" "$KIT.tmp/scenes/$s/" ;;
    esac
  done
done
cp scenes/*.toml "$KIT.tmp/scenes/manifests/"
[ -f "$SCENE_DIR/PROVENANCE.md" ] && cp "$SCENE_DIR/PROVENANCE.md" "$KIT.tmp/scenes/"

# 4. The runner and what the kit is.
cp scripts/gpu-run.sh "$KIT.tmp/run.sh"
chmod +x "$KIT.tmp/run.sh" "$KIT.tmp/bin/siroh" "$KIT.tmp"/tests/*
{
  echo "siroh GPU kit (issue 14): run with ./run.sh (settings: see its header)"
  echo "commit $(git rev-parse --short HEAD)$(git diff --quiet HEAD -- src glsl tests build.rs Cargo.toml Cargo.lock || echo ' + uncommitted changes')  $(git log -1 --format=%s | cut -c1-80)"
  echo "packed $(date -u +%Y-%m-%dT%H:%M:%SZ) on $(uname -srm), $(rustc --version 2>/dev/null), profile release$([ "${GPU_PACK_BUILD:-1}" = 0 ] && echo ', binaries of the previous build (GPU_PACK_BUILD=0)')"
  echo "CARGO_BIN_EXE_siroh baked into the cli tests: $BAKED_BIN"
  echo "siroh bench flags: $("$KIT.tmp/bin/siroh" bench --help | grep -o -- '--[a-z0-9-]*' | sort -u | tr '\n' ' ')"
  echo
  (cd "$KIT.tmp" && find . -type f ! -name MANIFEST.txt ! -name SHA256SUMS | sort | xargs du -b --apparent-size | awk '{printf "%10d  %s\n", $1, $2}')
} >"$KIT.tmp/MANIFEST.txt"
(cd "$KIT.tmp" && find . -type f ! -name SHA256SUMS ! -name MANIFEST.txt | sort | xargs sha256sum >SHA256SUMS)

size=$(du -sb "$KIT.tmp" | cut -f1)
if [ "$size" -gt $((LIMIT_MIB * 1024 * 1024)) ]; then
  echo "gpu-pack: the kit is $((size / 1024 / 1024)) MiB, over $LIMIT_MIB MiB" >&2; exit 1
fi
rm -rf "$KIT"
mv "$KIT.tmp" "$KIT"
say "wrote $KIT/ ($(awk "BEGIN {printf \"%.1f\", $size / 1048576}") MiB, $(find "$KIT" -type f | wc -l) files)"
