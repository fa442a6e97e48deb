#!/usr/bin/env bash
# Fill .whl/ with everything a GPU call of this project imports: the shared helper's stack plus
# the CLI's (tyro) and the end-to-end peer's (rejax TD3 and what it imports; decorator is
# tensorflow-probability's, and without it rejax's import fails on the GPU machine).
# Run once per checkout, from the project root: bash experiments/gpu/wheels.sh
set -euo pipefail
bash ../shared/device/wheels.sh \
  tyro==1.0.17 docstring-parser==0.18.0 typeguard==4.7.0 typing-extensions==4.16.0 \
  rejax==0.1.3 gymnax==0.0.9 distrax==0.1.9 tfp-nightly==0.26.0.dev20261128 decorator==5.3.2 \
  cloudpickle==3.1.3 gast==0.7.0 dm-tree==0.1.10 gymnasium==1.4.0 farama-notifications==0.0.6 \
  pyyaml==6.0.4 wrapt==2.5.2 tqdm==4.70.1
