# Stage 2 of the shipped estimator (src/endomotion/weights/estimator_default.pt): fine-tunes the stage-1
# ResNet-18 @120x160 (estimator/default.yaml, rho = 32 px) with the paper's rho = 48 px plus our camera-motion
# prior (half the pairs are coherent pans/zooms/rolls, docs/estimator.md), in bf16 autocast (about 2x faster
# than float32 on a CPU with AVX512-BF16). Start it from stage 1 with
# `--set init_weights=runs/estimator_default/estimator.pt` (the Makefile's `estimator` target).
_base_: default
rho: 48.0            # the paper's: covers the synthetic camera's largest 5-frame pans (~38 px)
camera_prior: 0.5
epochs: 10
steps_per_epoch: 300
lr: 3.0e-4
precision: bf16-mixed
seed: 1
# Recommended inference settings written into the export (chosen on `bench-estimators`, docs/estimator.md):
# bf16 where the hardware has it (same accuracy, ~1.6x faster on this CPU), one pass (inference_refine keeps
# its default 0: refinement did not help this network, border-repeated warps cost it more than the residual gains).
inference_amp: auto
