#!/usr/bin/env bash
# The kit's dry run here (make gpu-pack-check): copy the packed folder alone into a clean temporary
# directory and run its runner there as the GPU machine would, but on lavapipe with the short preset:
# no cargo on PATH (checked), the environment emptied, and (where `unshare` can make a private mount
# namespace, i.e. as root) the build tree, the shared scenes and the system's Vulkan loader and
# validation layer hidden, so the run can only use what the kit carries (its .debs are unpacked into
# a scratch prefix: KIT_VK=prefix; lavapipe's ICD is the one thing taken from this machine).
# Then checks what came back: exit status, at most 8 files of at most 16 MiB each with plain names.
# Usage: scripts/gpu-pack-check.sh [KIT_DIR]   Settings: KIT_DEVICE (default llvmpipe), KIT_PRESET
# (default dry), GPU_CHECK_HIDE=0 to skip the hiding, GPU_CHECK_KEEP=1 to keep the temporary folder.
set -uo pipefail
cd "$(dirname "$0")/.."
KIT=${1:-${GPU_KIT:-gpu-kit}}
[ -x "$KIT/run.sh" ] || { echo "gpu-pack-check: no kit at $KIT (make gpu-pack first)" >&2; exit 1; }
D=$(mktemp -d "${TMPDIR:-/tmp}/siroh-kit-check.XXXXXX")
cp -a "$KIT" "$D/kit"
mkdir -p "$D/out" "$D/tmp"
: >"$D/emptyfile"
echo "gpu-pack-check: kit copied to $D/kit ($(du -sh "$D/kit" | cut -f1)); output $D/out"

BAKED_BIN=""; . "$KIT/kit.env"
SCENES=${SIROH_SCENE_DIR:-$PWD/../shared/scenes}
hide=()
if [ "${GPU_CHECK_HIDE:-1}" = 1 ] && [ "$(id -u)" -eq 0 ] && unshare -m --propagation private true 2>/dev/null; then
  i=0
  for p in "$(dirname "$BAKED_BIN")" "$(cd "$SCENES" 2>/dev/null && pwd)" "$(cd ../shared/reference 2>/dev/null && pwd)" \
           /usr/share/vulkan/explicit_layer.d; do
    [ -n "$p" ] && [ -d "$p" ] && { i=$((i + 1)); mkdir -p "$D/empty$i"; hide+=("mount --bind $D/empty$i $p"); }
  done
  for f in /usr/lib/x86_64-linux-gnu/libvulkan.so.1.* /usr/lib/x86_64-linux-gnu/libVkLayer_khronos_validation.so; do
    [ -f "$f" ] && hide+=("mount --bind $D/emptyfile $f")
  done
  echo "gpu-pack-check: hiding in a private mount namespace:"
  printf '    %s\n' "${hide[@]#mount --bind * }"
  wrap=(unshare -m --propagation private)
else
  echo "gpu-pack-check: not hiding the build tree and system Vulkan (needs root and unshare, or GPU_CHECK_HIDE=0)"
  wrap=()
fi
inner=""
for h in "${hide[@]}"; do inner+="$h && "; done
inner+='if command -v cargo >/dev/null 2>&1; then echo "gpu-pack-check: cargo is on PATH" >&2; exit 99; fi; '
inner+='echo "gpu-pack-check: no cargo on PATH ($PATH)"; cd "$WORKDIR" && exec ./kit/run.sh'
t0=$(date +%s)
"${wrap[@]}" env -i PATH=/usr/bin:/bin HOME="$D/tmp" TMPDIR="$D/tmp" LANG=C.UTF-8 WORKDIR="$D" OUT="$D/out" \
  KIT_PRESET="${KIT_PRESET:-dry}" KIT_DEVICE="${KIT_DEVICE:-llvmpipe}" KIT_VK="${KIT_VK:-prefix}" \
  ${KIT_TOTAL_S:+KIT_TOTAL_S=$KIT_TOTAL_S} ${KIT_SKIP:+KIT_SKIP="$KIT_SKIP"} ${KIT_TESTS:+KIT_TESTS="$KIT_TESTS"} \
  bash -c "$inner"
rc=$?
wall=$(($(date +%s) - t0))
echo "gpu-pack-check: runner exited $rc after ${wall}s"

bad=0
n=$(find "$D/out" -type f | wc -l)
echo "gpu-pack-check: $n files came back:"
(cd "$D/out" && ls -la | tail -n +4 | awk '{printf "    %10d  %s\n", $5, $9}')
[ "$n" -le 8 ] || { echo "gpu-pack-check: more than 8 files" >&2; bad=1; }
while IFS= read -r f; do
  [ "$(stat -c %s "$f")" -le $((16 * 1024 * 1024)) ] || { echo "gpu-pack-check: $f is over 16 MiB" >&2; bad=1; }
  [[ "$(basename "$f")" =~ ^[A-Za-z0-9._-]+$ ]] || { echo "gpu-pack-check: bad name $f" >&2; bad=1; }
done < <(find "$D/out" -type f)
for f in run.log summary.txt info.json bench.json bench.md render.exr render.png logs.tar.gz; do
  [ -s "$D/out/$f" ] || { echo "gpu-pack-check: $f missing or empty" >&2; bad=1; }
done
if [ "$rc" -eq 0 ] && [ "$bad" -eq 0 ]; then
  echo "gpu-pack-check: PASS (${wall}s)"
else
  echo "gpu-pack-check: FAIL (runner exit $rc, output check $([ $bad -eq 0 ] && echo ok || echo failed)); files kept in $D" >&2
  exit 1
fi
[ "${GPU_CHECK_KEEP:-0}" = 1 ] && echo "gpu-pack-check: kept $D" || rm -rf "$D"
