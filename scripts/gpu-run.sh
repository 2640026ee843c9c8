#!/usr/bin/env bash
# The runner of the packed GPU kit (issue 14). `make gpu-pack` copies this file into gpu-kit/run.sh;
# it needs nothing outside the kit folder but bash, coreutils (timeout), tar, xz or python3, and a
# Vulkan driver: no cargo, no apt, no network. Run it from anywhere:  gpu-kit/run.sh
#
# Steps (each budgeted with `timeout`, every one attempted even when an earlier one failed):
#   setup     check the kit (sha256), find or unpack the Vulkan loader and validation layer, unpack scenes
#   info      siroh info --scan 16 --validation
#   test-*    each GPU test executable, under validation (the tests enable it themselves)
#   validate  siroh validate sibenik --validation
#   bench     siroh bench sibenik conference, every ray distribution
#   kernels   siroh kernels sibenik conference (every traversal loop and the quantized kernels against if-if), where present
#   wide      siroh wide sibenik conference (binary against 4-, 8-wide and compressed 8-wide trees), where present
#   render    siroh render sibenik to EXR + PNG
# At most 8 files land in the output folder ($OUT when set, else ./gpu-out): run.log (this transcript),
# summary.txt, info.json, bench.json, bench.md, render.exr, render.png, logs.tar.gz (every step's full
# log and every other file written). Exit status 0 only when every step passed.
#
# Settings (environment):
#   KIT_DEVICE=SUBSTR|INDEX  Vulkan device for every command and test (default: siroh's own choice,
#                            discrete > integrated > CPU); e.g. KIT_DEVICE=llvmpipe, KIT_DEVICE=nvidia
#   KIT_PRESET=gpu|dry       gpu (default): budgets for one H100-class GPU, whole run <= 8 min;
#                            dry: short budgets, fewer frames and smaller images, for lavapipe
#   KIT_TOTAL_S=N            hard limit of the whole run in seconds (gpu: 450, dry: 900); a step is
#                            cut to what is left once the budgets of validate, bench and render are
#                            kept back (the tests can only eat into their own time), and skipped
#                            when under 5 s remain
#   KIT_VK=auto|system|root|prefix  where the Vulkan loader and layer come from: system (already
#                            installed), root (dpkg -x the kit's .debs into / and ldconfig), prefix
#                            (dpkg -x into a scratch folder, used through LD_LIBRARY_PATH and
#                            VK_LAYER_PATH). auto (default): system when both are found, else root
#                            when run as root, else prefix
#   KIT_TESTS="a b"          test executables to run (default: every one in tests/)
#   KIT_SKIP="bench render"  steps to skip
#   KIT_BENCH_FRAMES, KIT_BENCH_REPEAT, KIT_BENCH_SIZE, KIT_BENCH_RAYS, KIT_BENCH_BUDGET_S,
#   KIT_BENCH_EXTRA          bench settings (frames are cut before scenes: lower KIT_BENCH_FRAMES
#                            first if the bench does not fit its budget)
#   KIT_T_<STEP>=SECONDS     a step's budget, e.g. KIT_T_BENCH=200, KIT_T_TEST_CLI_GPU=120
#   KIT_KEEP=1               keep the scratch folder (its path is printed)
set -uo pipefail

KIT=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
export PATH="$PATH:/usr/sbin:/sbin"   # ldconfig
OUTDIR=${OUT:-$PWD/gpu-out}
mkdir -p "$OUTDIR" || { echo "run.sh: cannot create output folder $OUTDIR" >&2; exit 2; }
OUTDIR=$(cd "$OUTDIR" && pwd)
WORK=$(mktemp -d "${TMPDIR:-/tmp}/siroh-gpu-run.XXXXXX")
LOGS=$WORK/logs
mkdir -p "$LOGS"
T0=$(date +%s)

# Everything printed also goes to run.log.
exec > >(tee "$OUTDIR/run.log") 2>&1
TEE_PID=$!

PRESET=${KIT_PRESET:-gpu}
case "$PRESET" in
  gpu) : "${KIT_TOTAL_S:=450}" ;;
  dry) : "${KIT_TOTAL_S:=900}" ;;
  *) echo "run.sh: KIT_PRESET must be gpu or dry, not $PRESET"; exit 2 ;;
esac
DEADLINE=$((T0 + KIT_TOTAL_S))
RESULTS=()   # "name|status|seconds|note"
RESERVE=0    # seconds kept back for the steps after this one (so the bench always gets its budget)
FAILED=0

now() { date -u +%H:%M:%S; }
say() { echo "[$(now) +$(($(date +%s) - T0))s] $*"; }
record() { # name status seconds note
  RESULTS+=("$1|$2|$3|$4")
  case "$2" in pass|skip) ;; *) FAILED=1 ;; esac
}
budget() { # step-name default-seconds -> seconds (KIT_T_<STEP> overrides)
  local v="KIT_T_$(echo "$1" | tr 'a-z-' 'A-Z_')"
  echo "${!v:-$2}"
}
skipped() { [[ " ${KIT_SKIP:-} " == *" $1 "* ]]; }

# step NAME BUDGET CMD...: run CMD with stdout+stderr to logs/NAME.log under `timeout`, print its tail.
step() {
  local name=$1 want=$2; shift 2
  if skipped "$name"; then say "step $name: skipped (KIT_SKIP)"; record "$name" skip 0 "KIT_SKIP"; return 0; fi
  local left=$((DEADLINE - $(date +%s) - 8 - RESERVE))
  if [ "$left" -lt 5 ]; then
    say "step $name: SKIPPED, no time left under KIT_TOTAL_S=$KIT_TOTAL_S"
    record "$name" "no-time" 0 "KIT_TOTAL_S reached"; return 1
  fi
  local b=$want
  [ "$b" -gt "$left" ] && b=$left
  say "step $name: start (budget ${b}s): $*"
  local t=$(date +%s) rc
  ( cd "${STEP_CWD:-$WORK}" && exec timeout -k 10 "$b" "$@" ) >"$LOGS/$name.log" 2>&1
  rc=$?
  local dt=$(($(date +%s) - t))
  local n; n=$(wc -l <"$LOGS/$name.log")
  if [ "$n" -le 40 ]; then sed 's/^/    /' "$LOGS/$name.log"; else
    echo "    ... ($n lines, last 25; the whole log is logs/$name.log in logs.tar.gz)"
    tail -n 25 "$LOGS/$name.log" | sed 's/^/    /'
  fi
  if [ "$rc" -eq 0 ]; then say "step $name: pass (${dt}s)"; record "$name" pass "$dt" ""
  elif [ "$rc" -eq 124 ] || [ "$rc" -eq 137 ]; then
    say "step $name: TIMEOUT after ${dt}s (budget ${b}s)"; record "$name" timeout "$dt" "budget ${b}s"
  else say "step $name: FAIL rc=$rc (${dt}s)"; record "$name" "fail" "$dt" "rc=$rc"; fi
  return "$rc"
}

say "siroh GPU kit runner: kit $KIT, output $OUTDIR, scratch $WORK, preset $PRESET, limit ${KIT_TOTAL_S}s"
[ -f "$KIT/MANIFEST.txt" ] && sed -n '1,6p' "$KIT/MANIFEST.txt" | sed 's/^/    /'
echo "    host: $(uname -srm); $(ldd --version 2>/dev/null | head -1); user $(id -un 2>/dev/null || id -u); $(nproc) cores"
command -v nvidia-smi >/dev/null 2>&1 && nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader 2>/dev/null | sed 's/^/    nvidia-smi: /'
command -v cargo >/dev/null 2>&1 && echo "    note: cargo is on PATH ($(command -v cargo)); the kit does not use it"

# ---------------------------------------------------------------- setup
setup_ok=1
ts=$(date +%s)
say "step setup: checking the kit"
if (cd "$KIT" && sha256sum --quiet -c SHA256SUMS) >"$LOGS/setup.log" 2>&1; then
  echo "    sha256: every kit file matches SHA256SUMS"
else
  echo "    sha256: MISMATCH (see logs/setup.log):"; tail -5 "$LOGS/setup.log" | sed 's/^/      /'; setup_ok=0
fi
# The test executables were compiled with CARGO_BIN_EXE_siroh baked in (kit.env names it): put the
# kit's siroh there when that path is free (as root on a bare machine); a file already there is
# used by the tests instead and reported.
BAKED_BIN=""
[ -f "$KIT/kit.env" ] && . "$KIT/kit.env"
chmod +x "$KIT"/bin/* "$KIT"/tests/* 2>/dev/null
if [ -n "$BAKED_BIN" ]; then
  if [ -e "$BAKED_BIN" ] || [ -L "$BAKED_BIN" ]; then
    if cmp -s "$BAKED_BIN" "$KIT/bin/siroh"; then echo "    CARGO_BIN_EXE_siroh $BAKED_BIN: the kit's siroh"
    else echo "    WARNING: CARGO_BIN_EXE_siroh $BAKED_BIN exists and is not the kit's siroh: cli tests run that one"; fi
  elif mkdir -p "$(dirname "$BAKED_BIN")" 2>/dev/null && ln -s "$KIT/bin/siroh" "$BAKED_BIN" 2>/dev/null; then
    echo "    CARGO_BIN_EXE_siroh $BAKED_BIN -> $KIT/bin/siroh (link made)"
  else
    echo "    WARNING: cannot create $BAKED_BIN (CARGO_BIN_EXE_siroh of the cli tests; needs root): test-cli_gpu will fail"
    setup_ok=0
  fi
fi

# Vulkan loader and validation layer.
# Not `grep -q`: it exits at the first match and `ldconfig -p` then dies of SIGPIPE, which
# `pipefail` turns into a failure (seen: 1 run in 5).
have_loader() { ldconfig -p 2>/dev/null | grep 'libvulkan\.so\.1 ' >/dev/null; }
have_layer() {
  local d
  for d in ${VK_LAYER_PATH:+${VK_LAYER_PATH//:/ }} /usr/share/vulkan/explicit_layer.d /usr/local/share/vulkan/explicit_layer.d /etc/vulkan/explicit_layer.d; do
    [ -f "$d/VkLayer_khronos_validation.json" ] && return 0
  done
  return 1
}
VKMODE=${KIT_VK:-auto}
if [ "$VKMODE" = auto ]; then
  if have_loader && have_layer; then VKMODE=system
  elif [ "$(id -u)" -eq 0 ] && command -v dpkg >/dev/null 2>&1; then VKMODE=root
  else VKMODE=prefix; fi
fi
unpack_debs() { # dest [package-name-prefix...]: the kit's .debs (all, or those named) into dest
  local dest=$1 f ok=1 p; shift
  local want=("$@"); [ ${#want[@]} -eq 0 ] && want=("")
  for p in "${want[@]}"; do for f in "$KIT"/debs/"$p"*.deb; do
    [ -f "$f" ] || { ok=0; continue; }
    echo "    unpacking $(basename "$f") into $dest"
    if command -v dpkg >/dev/null 2>&1; then dpkg -x "$f" "$dest" || ok=0
    else (cd "$dest" && ar p "$f" data.tar.xz | tar xJ) || ok=0; fi
  done; done
  [ "$ok" -eq 1 ]
}
case "$VKMODE" in
  system) echo "    vulkan: loader and validation layer already installed (KIT_VK=system): not unpacking" ;;
  root)
    # Only what is missing: an installed loader is not replaced by the kit's.
    pk=(); have_loader || pk+=(libvulkan1_); have_layer || pk+=(vulkan-validationlayers_)
    if unpack_debs / "${pk[@]}" && ldconfig; then echo "    vulkan: unpacked ${pk[*]} into / and ran ldconfig (KIT_VK=root)"
    else echo "    vulkan: FAILED to unpack the .debs into /"; setup_ok=0; fi ;;
  prefix)
    VKP=$WORK/vkroot; mkdir -p "$VKP"
    if unpack_debs "$VKP"; then
      export LD_LIBRARY_PATH="$VKP/usr/lib/x86_64-linux-gnu${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
      export VK_LAYER_PATH="$VKP/usr/share/vulkan/explicit_layer.d"
      echo "    vulkan: unpacked the .debs into $VKP; LD_LIBRARY_PATH and VK_LAYER_PATH point there"
    else echo "    vulkan: FAILED to unpack the .debs into $VKP"; setup_ok=0; fi ;;
  *) echo "    vulkan: KIT_VK must be auto, system, root or prefix, not $VKMODE"; setup_ok=0 ;;
esac
# The layer needs libstdc++ (GLIBCXX_3.4.30): when the machine's is missing or older, use the kit's.
layer_so=""
for d in ${LD_LIBRARY_PATH:+${LD_LIBRARY_PATH//:/ }} /usr/lib/x86_64-linux-gnu /usr/local/lib; do
  [ -f "$d/libVkLayer_khronos_validation.so" ] && { layer_so=$d/libVkLayer_khronos_validation.so; break; }
done
if [ -n "$layer_so" ] && ldd "$layer_so" 2>&1 | grep -q -E 'not found'; then
  FB=$WORK/fallback; mkdir -p "$FB"
  for f in "$KIT"/debs/fallback/*.deb; do dpkg -x "$f" "$FB" 2>/dev/null || (cd "$FB" && ar p "$f" data.tar.xz | tar xJ); done
  export LD_LIBRARY_PATH="${LD_LIBRARY_PATH:+$LD_LIBRARY_PATH:}$FB/usr/lib/x86_64-linux-gnu:$FB/lib/x86_64-linux-gnu"
  echo "    layer: $layer_so lacked a library; added the kit's libstdc++/libgcc from $FB"
  ldd "$layer_so" | grep 'not found' | sed 's/^/      still /'
fi
[ -n "$layer_so" ] && echo "    layer: $layer_so"
# The ICD: NVIDIA's manifest where the loader finds none of its own.
icd_found=0
for d in ${VK_DRIVER_FILES:+x} ${VK_ICD_FILENAMES:+x} /usr/share/vulkan/icd.d /etc/vulkan/icd.d /usr/local/share/vulkan/icd.d; do
  [ "$d" = x ] && { icd_found=1; break; }
  ls "$d"/*.json >/dev/null 2>&1 && { icd_found=1; echo "    icd: $(ls "$d"/*.json | tr '\n' ' ')"; break; }
done
if [ "$icd_found" -eq 0 ]; then
  nv=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
  if [ -f "$nv" ]; then
    export VK_DRIVER_FILES=$nv VK_ICD_FILENAMES=$nv
    echo "    icd: none installed; VK_DRIVER_FILES=$nv"
  else echo "    icd: WARNING no Vulkan driver manifest found (and no $nv)"; fi
fi
[ -n "${KIT_DEVICE:-}" ] && export SIROH_DEVICE=$KIT_DEVICE
DEV=(); [ -n "${KIT_DEVICE:-}" ] && DEV=(--device "$KIT_DEVICE")
# Ask the loader, under the validation layer and with one small kernel run (`--scan 1`): every
# later step fails on any warning or error message, the loader's own included (a second, broken
# driver manifest; an implicit layer whose library is missing), so the probe must see them too.
# When siroh finds no device (or not the one asked for) or a message arrives: name NVIDIA's
# manifest where it is there and not yet named, and ask again; then also turn the implicit
# layers off (VK_LOADER_LAYERS_DISABLE, loader ≥ 1.3.234) and ask once more.
probe() {
  timeout 60 "$KIT/bin/siroh" info --scan 1 --validation "${DEV[@]}" >"$LOGS/probe.log" 2>&1 &&
    grep -q 'selected:' "$LOGS/probe.log"
}
probe_ok=0
if probe; then probe_ok=1
else
  echo "    device probe: failed:"; tail -3 "$LOGS/probe.log" | sed 's/^/      /'
  cp "$LOGS/probe.log" "$LOGS/probe-1.log"
  nv=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
  if [ -f "$nv" ] && [ "${VK_DRIVER_FILES:-}" != "$nv" ]; then
    export VK_DRIVER_FILES=$nv VK_ICD_FILENAMES=$nv
    echo "    device probe: retrying with VK_DRIVER_FILES=$nv"
    if probe; then probe_ok=1
    else echo "    device probe: failed again:"; tail -3 "$LOGS/probe.log" | sed 's/^/      /'
      cp "$LOGS/probe.log" "$LOGS/probe-2.log"; fi
  fi
  if [ "$probe_ok" -eq 0 ] && [ -z "${VK_LOADER_LAYERS_DISABLE:-}" ]; then
    export VK_LOADER_LAYERS_DISABLE='~implicit~'
    echo "    device probe: retrying with VK_LOADER_LAYERS_DISABLE=~implicit~"
    if probe; then probe_ok=1; fi
  fi
fi
if [ "$probe_ok" -eq 1 ]; then echo "    device probe: $(grep 'selected:' "$LOGS/probe.log" | sed 's/^ *//')"
else echo "    device probe: FAILED (siroh info --scan 1 --validation):"; tail -8 "$LOGS/probe.log" | sed 's/^/      /'; setup_ok=0; fi

# Scenes: decompress into the scratch folder.
export SIROH_SCENE_DIR=$WORK/scenes
mkdir -p "$SIROH_SCENE_DIR"
unxz_to() { # src.xz dest
  if command -v xz >/dev/null 2>&1; then xz -dc "$1" >"$2"
  else python3 -c 'import lzma,shutil,sys; shutil.copyfileobj(lzma.open(sys.argv[1]), open(sys.argv[2],"wb"))' "$1" "$2"; fi
}
for sd in "$KIT"/scenes/*/; do
  s=$(basename "$sd"); [ "$s" = manifests ] && continue
  mkdir -p "$SIROH_SCENE_DIR/$s"
  for f in "$sd"*; do
    case "$f" in
      *.xz) unxz_to "$f" "$SIROH_SCENE_DIR/$s/$(basename "${f%.xz}")" || { echo "    scenes: FAILED to decompress $f"; setup_ok=0; } ;;
      *) cp "$f" "$SIROH_SCENE_DIR/$s/" ;;
    esac
  done
done
echo "    scenes: $(cd "$SIROH_SCENE_DIR" && du -sh --apparent-size . | cut -f1) in $SIROH_SCENE_DIR: $(cd "$SIROH_SCENE_DIR" && ls | tr '\n' ' ')"
# Test executables: xz in the kit (which must stay under 60 MiB), decompressed into the scratch
# folder; an uncompressed one (an older kit) is copied.
TESTS_DIR=$WORK/tests
mkdir -p "$TESTS_DIR"
for f in "$KIT"/tests/*; do
  case "$f" in
    *.xz) d="$TESTS_DIR/$(basename "${f%.xz}")"
          if unxz_to "$f" "$d"; then chmod +x "$d"; else echo "    tests: FAILED to decompress $f"; setup_ok=0; fi ;;
    *) cp -p "$f" "$TESTS_DIR/" ;;
  esac
done
echo "    tests: $(ls "$TESTS_DIR" | tr '\n' ' ')in $TESTS_DIR"
export RUST_BACKTRACE=1
if [ "$setup_ok" -eq 1 ]; then say "step setup: pass ($(($(date +%s) - ts))s)"; record setup pass $(($(date +%s) - ts)) ""
else say "step setup: FAIL ($(($(date +%s) - ts))s): carrying on"; record setup fail $(($(date +%s) - ts)) "see above"; fi

S=$KIT/bin/siroh
# ---------------------------------------------------------------- presets
if [ "$PRESET" = gpu ]; then
  : "${KIT_BENCH_FRAMES:=16}" "${KIT_BENCH_REPEAT:=3}" "${KIT_BENCH_SIZE:=512x512}" "${KIT_BENCH_BUDGET_S:=40}"
  RENDER_SIZE=512x512; VALIDATE_ARGS=(); TB=(20 25 30 30 40 30 30 80); T_INFO=30; T_VALIDATE=45; T_BENCH=150; T_RENDER=30; T_KERNELS=40; T_WIDE=30
  KERNELS_ARGS=(--frames 8 --rounds 3 --size 512x512)
  WIDE_ARGS=(--frames 4 --rounds 3 --size 512x512)
else
  : "${KIT_BENCH_FRAMES:=2}" "${KIT_BENCH_REPEAT:=2}" "${KIT_BENCH_SIZE:=128x128}" "${KIT_BENCH_BUDGET_S:=5}"
  RENDER_SIZE=256x256; VALIDATE_ARGS=(--size 64x64 --brute 128); TB=(60 120 240 240 300 240 240 600); T_INFO=60; T_VALIDATE=60; T_BENCH=120; T_RENDER=60; T_KERNELS=120; T_WIDE=120
  KERNELS_ARGS=(--frames 1 --rounds 1 --size 64x64 --rays primary,shadow --heuristic sah)
  WIDE_ARGS=(--frames 1 --rounds 1 --size 64x64 --rays primary,interior)
fi
: "${KIT_BENCH_RAYS:=primary,shadow,ao,diffuse,interior,exterior}"
# Per-test budgets, in the order unit_gpu gpu_runtime gpu_trace gpu_agreement hard_cases self_intersection cli_info cli_gpu.
test_budget() {
  case "$1" in unit_gpu) echo "${TB[0]}" ;; gpu_runtime) echo "${TB[1]}" ;; gpu_trace) echo "${TB[2]}" ;;
    gpu_agreement) echo "${TB[3]}" ;; hard_cases) echo "${TB[4]}" ;; self_intersection) echo "${TB[5]}" ;;
    cli_info) echo "${TB[6]}" ;; cli_gpu) echo "${TB[7]}" ;; *) echo 60 ;; esac
}

T_VALIDATE=$(budget validate $T_VALIDATE); T_BENCH=$(budget bench $T_BENCH); T_RENDER=$(budget render $T_RENDER)
T_REPORT=0; "$S" --help 2>/dev/null | grep -q 'bench-report' && T_REPORT=20
# `siroh kernels` (every traversal loop against if-if, paired) where this siroh has it.
"$S" --help 2>/dev/null | grep -q '^  kernels' || T_KERNELS=0
T_KERNELS=$(budget kernels $T_KERNELS)
# `siroh wide` (binary against 4-, 8-wide and compressed 8-wide trees — its default widths 2,4,8,8c —
# SIROH against SAH at each width, paired).
"$S" --help 2>/dev/null | grep -q '^  wide' || T_WIDE=0
T_WIDE=$(budget wide $T_WIDE)
# ---------------------------------------------------------------- info
step info "$(budget info $T_INFO)" "$S" info --scan 16 --validation "${DEV[@]}" --json "$WORK/info.json"

# ---------------------------------------------------------------- tests
# Every GPU test turns the validation layer on itself and fails on any message (SPEC §5); they run
# in a scratch working folder (TMPDIR too).
# The harness's own check first (gpu_runtime plants a validation error), the slow cli tests last.
ORDER="unit_gpu gpu_runtime gpu_trace gpu_agreement hard_cases self_intersection cli_info cli_gpu"
if [ -z "${KIT_TESTS:-}" ]; then
  KIT_TESTS=""
  for t in $ORDER; do [ -e "$TESTS_DIR/$t" ] && KIT_TESTS+="$t "; done
  for t in $(cd "$TESTS_DIR" && ls); do [[ " $ORDER " == *" $t "* ]] || KIT_TESTS+="$t "; done
fi
TESTS=$KIT_TESTS
RESERVE=$((T_VALIDATE + T_BENCH + T_REPORT + T_RENDER))
for t in $TESTS; do
  [ -x "$TESTS_DIR/$t" ] || { say "step test-$t: FAIL, no such test executable"; record "test-$t" fail 0 "missing"; continue; }
  filter=(); [ "$t" = unit_gpu ] && filter=(gpu::)
  mkdir -p "$WORK/run-$t"
  STEP_CWD=$WORK/run-$t step "test-$t" "$(budget "test-$t" "$(test_budget "$t")")" \
    env TMPDIR="$WORK/run-$t" "$TESTS_DIR/$t" "${filter[@]}"
  grep -E '^test result|panicked|FAILED|^failures:' "$LOGS/test-$t.log" 2>/dev/null | head -5 | sed 's/^/    = /'
done

# ---------------------------------------------------------------- validate
# The issue's steps (tests, validate, bench and its report, render) hold time back for each other;
# `kernels` and `wide` are extras that take what is left and hold none back (their budgets, 120 s
# each in the dry preset where they need seconds, once pushed validate out of a dry run).
RESERVE=$((T_BENCH + T_REPORT + T_RENDER))
step validate "$T_VALIDATE" "$S" validate sibenik --validation "${DEV[@]}" "${VALIDATE_ARGS[@]}" --json "$WORK/validate.json"

# ---------------------------------------------------------------- bench
BHELP=$("$S" bench --help 2>/dev/null)
BENCH=("$S" bench sibenik conference "${DEV[@]}" --quiet --rays "$KIT_BENCH_RAYS" --frames "$KIT_BENCH_FRAMES"
       --repeat "$KIT_BENCH_REPEAT" --size "$KIT_BENCH_SIZE"
       --json "$WORK/bench.json" --md "$WORK/bench.md" --csv "$WORK/bench.csv" --svg-dir "$WORK/svg")
# The newer bench (adaptive rounds under a time budget) takes --budget-s: use it when this siroh has it.
if grep -q -- '--budget-s' <<<"$BHELP"; then BENCH+=(--budget-s "$KIT_BENCH_BUDGET_S"); fi
[ "$PRESET" = dry ] && grep -q -- '--build-repeat' <<<"$BHELP" && BENCH+=(--build-repeat 1)
# shellcheck disable=SC2206
[ -n "${KIT_BENCH_EXTRA:-}" ] && BENCH+=($KIT_BENCH_EXTRA)
mkdir -p "$WORK/svg"
RESERVE=$((T_REPORT + T_RENDER))
step bench "$T_BENCH" "${BENCH[@]}"
# A JSON the bench wrote (whole, or per scene so far where the bench writes it as it goes) gets its
# tables recomputed by `siroh bench-report` when this siroh has that command.
if [ -s "$WORK/bench.json" ] && "$S" --help 2>/dev/null | grep -q 'bench-report'; then
  RESERVE=$T_RENDER
  step bench-report "$T_REPORT" "$S" bench-report "$WORK/bench.json" --md "$WORK/bench-report.md"
fi

# ---------------------------------------------------------------- kernels
if [ "$T_KERNELS" -gt 0 ]; then
  RESERVE=$T_RENDER
  step kernels "$T_KERNELS" "$S" kernels sibenik conference --validation "${DEV[@]}" "${KERNELS_ARGS[@]}" \
    --json "$WORK/kernels.json" --md "$WORK/kernels.md"
fi

# ---------------------------------------------------------------- wide
if [ "$T_WIDE" -gt 0 ]; then
  RESERVE=$T_RENDER
  step wide "$T_WIDE" "$S" wide sibenik conference --validation "${DEV[@]}" "${WIDE_ARGS[@]}" \
    --json "$WORK/wide.json" --md "$WORK/wide.md"
fi

# ---------------------------------------------------------------- render
RESERVE=0
step render "$T_RENDER" "$S" render sibenik --validation "${DEV[@]}" --size "$RENDER_SIZE" \
  --out "$WORK/render.exr" --png "$WORK/render.png"

# ---------------------------------------------------------------- results
say "collecting results into $OUTDIR"
for f in info.json bench.json bench.md render.exr render.png; do
  if [ -f "$WORK/$f" ]; then
    if [ "$(stat -c %s "$WORK/$f")" -le $((16 * 1024 * 1024)) ]; then cp "$WORK/$f" "$OUTDIR/$f"
    else echo "    $f is over 16 MiB: it goes into logs.tar.gz instead"; cp "$WORK/$f" "$LOGS/"; fi
  fi
done
# Everything else written (bench.csv, SVGs, validate.json, cost map, test scratch) joins the logs.
for f in "$WORK"/*; do
  b=$(basename "$f")
  # Not the decompressed test executables (tens of MB) nor the tests' scratch folders (EXRs):
  # with them the archive outgrew what comes back and only the step logs were kept.
  case "$b" in logs|scenes|vkroot|fallback|tests|run-*|info.json|bench.json|bench.md|render.exr|render.png) continue ;; esac
  cp -r "$f" "$LOGS/" 2>/dev/null
done

{
  echo "siroh GPU kit run, $(date -u +%Y-%m-%dT%H:%M:%SZ), preset $PRESET, device ${KIT_DEVICE:-default}, vulkan $VKMODE"
  [ -f "$KIT/MANIFEST.txt" ] && grep -E '^(commit|packed)' "$KIT/MANIFEST.txt"
  printf '%-26s %-8s %7s  %s\n' step status seconds note
  for r in "${RESULTS[@]}"; do
    IFS='|' read -r n st sec note <<<"$r"
    printf '%-26s %-8s %7s  %s\n' "$n" "$st" "$sec" "$note"
  done
  echo "total ${KIT_TOTAL_S}s allowed, $(($(date +%s) - T0))s used"
} >"$WORK/summary.txt"
cat "$WORK/summary.txt"
cp "$WORK/summary.txt" "$OUTDIR/summary.txt"
overall=$FAILED
say "finished: $([ "$overall" -eq 0 ] && echo 'every step passed' || echo 'SOME STEPS FAILED (see summary)'), $(($(date +%s) - T0))s"
# Close the transcript, then pack the logs (run.log is complete by now).
exec >&- 2>&-
wait "$TEE_PID" 2>/dev/null
tar -C "$WORK" --exclude='shader_validation_cache*' -czf "$OUTDIR/logs.tar.gz" logs 2>/dev/null
if [ "$(stat -c %s "$OUTDIR/logs.tar.gz")" -gt $((16 * 1024 * 1024)) ]; then
  # Too big to come back: keep the step logs, drop the rest.
  tar -C "$WORK" -czf "$OUTDIR/logs.tar.gz" $(cd "$WORK" && ls logs/*.log) 2>/dev/null
fi
[ "${KIT_KEEP:-0}" = 1 ] || rm -rf "$WORK"
exit "$overall"
