# Stage 1 of the estimator shipped in src/endomotion/weights/estimator_default.pt: a ResNet-18 at 120x160 (the
# CPU-friendly choice), trained on CPU on synthetic still-camera laparoscopy (procedural tissue and tissue
# mosaicked from ../shared/data/endo_crops_240x320.npy). Retrain with `make estimator` (see docs/estimator.md).
# Batch 32, lr halved every lr_step epochs and seed 0 are EstimatorTrainConfig's defaults.
backbone: resnet18
input_size: [120, 160]
rho: 32.0            # px at 240x320: synthetic camera motions at dn = 5 are mostly below this
epochs: 8
steps_per_epoch: 75
val_steps: 10
lr: 1.0e-3
lr_step: 3
num_workers: 2
precision: "32"
db_split: null       # every video of the DB (validation holds out the end of each segment)
half_export: true    # fp16 storage: ~22 MB
