#!/bin/bash
# The GPU measurements of da_pose and rgbd_recon, as one prepared run for a machine with one GPU
# (~5 min on an H100; nothing here is needed on the CPU, where the same scripts run
# with --device cpu):
#   da_pose:    per-frame inference with and without Eq. 6's refinement, training images/s, at the
#               cpu (128 px) and paper (256 px) presets (target: under 60 ms per frame with refinement);
#   rgbd_recon: the network's forward and peak memory per preset (random weights), then the shipped
#               model on three held-out frames: forward + coarse-to-fine meshing of both SDFs at
#               128^3 per image, peak memory, and the dense meshes for comparison (target: under
#               0.34 s per image; the RGB-D paper: 3.429 s and 4,125 MB on an RTX 4090).
#
# The device image has PyTorch, numpy, scipy and scikit-image but not all of hoikit's dependencies:
# carry their wheels. Here, once, in the repository root:
#   echo /.whl/ >> .git/info/exclude
#   python3 -m pip download --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
#     --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 -d .whl \
#     trimesh==5.2.5 libigl==2.6.3 fast-simplification==0.2.0 moderngl==5.13.0 glcontext==3.1.0 plotly==7.2.0
# then the device tool's run with command "bash benchmarks/gpu_session.sh", carry [".whl"],
# timeout_s 540. Everything lands in $OUT (gpu.txt, bm_da_pose.md, bm_rgbd_recon.txt, log.txt).
#
# A dry run of the same steps on the CPU with the smallest sizes (seconds, to check the script):
#   DEVICE=cpu QUICK=1 OUT=/tmp/gpu_dry PYTHON=.venv/bin/python bash benchmarks/gpu_session.sh
set -u
cd "$(dirname "$0")/.."
OUT=${OUT:-out/gpu_session}
DEVICE=${DEVICE:-cuda}
PYTHON=${PYTHON:-python3}
mkdir -p "$OUT"
exec > >(tee "$OUT/log.txt") 2>&1
export PYTHONUNBUFFERED=1
if [ -d .whl ] && ls .whl/*.whl > /dev/null 2>&1; then
  "$PYTHON" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site .whl/*.whl \
    || { echo "installing the carried wheels failed"; exit 1; }
  export PYTHONPATH=/tmp/site:$PWD/src
else
  export PYTHONPATH=$PWD/src
fi
if [ "${QUICK:-0}" = 1 ]; then
  DA="--presets cpu-tiny --repeats 1 --batch 2"; RG="--presets cpu-tiny --resolution 32 --frames 1"
else
  DA="--presets cpu paper --repeats 5 --batch 8"; RG="--presets cpu,paper --resolution 128 --frames 3"
fi
step() { echo; echo "== $1 ($(date +%T))"; }
rc=0

step "machine"
{ command -v nvidia-smi > /dev/null && nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv
  "$PYTHON" -c "import torch; print('torch', torch.__version__, 'cuda', torch.cuda.is_available())"
  nproc; } | tee "$OUT/gpu.txt"
"$PYTHON" -c "import hoikit.pipelines.da_pose, hoikit.pipelines.rgbd_recon" || { echo "hoikit does not import"; exit 1; }

step "da_pose: inference (with / without refinement) and training"
timeout 240 "$PYTHON" benchmarks/bm_da_pose.py --device "$DEVICE" --threads 4 $DA --twin | tee "$OUT/bm_da_pose.md"
[ "${PIPESTATUS[0]}" = 0 ] || rc=1

step "rgbd_recon: network per preset, then the shipped model with meshing at 128^3"
timeout 240 "$PYTHON" benchmarks/bm_rgbd_recon.py --device "$DEVICE" $RG --no-meshing --ckpt shipped --dense \
  | tee "$OUT/bm_rgbd_recon.txt"
[ "${PIPESTATUS[0]}" = 0 ] || rc=1

step "done, rc $rc"
exit $rc
