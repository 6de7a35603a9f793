# Stage 3 of the shipped estimator (src/endomotion/weights/estimator_default.pt): fine-tunes stage 2
# (estimator/finetune.yaml) with our camera-fixed shading augmentation on 70 % of the pairs (a random
# vignette and illumination gradient multiplied into both frames after the synthetic warp, docs/estimator.md).
# Stage 2 underestimated pans by 15-25 % wherever the video has a vignette that stays with the camera.
# Start it from stage 2 with `--set init_weights=runs/estimator_default_ft/estimator.pt` (Makefile `estimator`).
_base_: finetune
camera_shading: 0.7
epochs: 12
lr: 2.0e-4
seed: 2
