# Stage 3 of the shipped estimator (src/endomotion/weights/estimator_default.pt): fine-tunes stage 2
# (estimator_default_finetune.yaml) with our camera-fixed shading augmentation on 70 % of the pairs (a random
# vignette and illumination gradient multiplied into both frames after the synthetic warp, docs/estimator.md).
# Stage 2 underestimated pans by 15-25 % wherever the video has a vignette that stays with the camera.
# Start it from stage 2 with `--set init_weights=runs/estimator_default_ft/estimator.pt` (Makefile `estimator`).
backbone: resnet18
input_size: [120, 160]
rho: 48.0
camera_prior: 0.5
camera_shading: 0.7
batch_size: 32
epochs: 12
steps_per_epoch: 300
val_steps: 10
lr: 2.0e-4
lr_step: 3
lr_gamma: 0.5
num_workers: 2
precision: bf16-mixed
db_split: null
half_export: true
seed: 2
inference_amp: auto
inference_refine: 0
