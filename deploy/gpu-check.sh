#!/bin/sh
# The device checks for a machine with an NVIDIA GPU, in one run of about six minutes:
#   1. the edge model on CUDA (`edgeis bench edge --device cuda`): the bundled compact model,
#      and torchvision's ResNet-50 FPN with random weights (its latency split only), each with
#      and without the devices' priors (RPN, heads, total) and in batches of 1-8 -- the figures
#      the paper's -46% RPN / -43% heads / -48% total are compared with, and a GPU profile for
#      `edgeis field --edge-profile bench:PATH`;
#   2. the 8-device field load test (5 devices on WiFi, 3 on LTE, eight device processes at
#      their cameras' rate) with the servers' Mask R-CNN on CUDA.
# Run it from the repository root with the project importable (installed, or PYTHONPATH=.).
# Results go to $OUT (default gpu-results); EDGEIS_PYTHON names the interpreter (default
# python3), EDGEIS_DEVICE the torch device (default cuda), FRAMES the frames each model is
# timed on (default 20), SECONDS_PER_STAGE the load test's stage (default 30).
set -eu
out="${OUT:-gpu-results}"
py="${EDGEIS_PYTHON:-python3}"
device="${EDGEIS_DEVICE:-cuda}"
frames="${FRAMES:-20}"
seconds="${SECONDS_PER_STAGE:-30}"
mkdir -p "$out"
"$py" -c 'import sys, torch; d = sys.argv[1]; print(torch.__version__, torch.cuda.get_device_name(d) if d.startswith("cuda") else d)' "$device" >"$out/device.txt"
"$py" -m edgeis.cli bench edge --device "$device" --weights default --frames "$frames" --repeats 2 \
    --json "$out/bench-edge-compact.json"
"$py" -m edgeis.cli bench edge --device "$device" --weights random:resnet50-fpn --frames "$frames" \
    --repeats 2 --json "$out/bench-edge-resnet50.json"
"$py" -m edgeis.cli loadtest --clients 8 --mix wifi-5ghz:5,lte:3 --seconds "$seconds" \
    --segmenter maskrcnn --server-device "$device" --json "$out/loadtest-8.json"
