# Fine-tunes the shipped estimator (src/endomotion/weights/estimator_default.pt, stage 3 = estimator/shading.yaml)
# on every real surgical image here: the real clip ../shared/data/endo.mp4 (250 frames, field of view cropped as
# prepare does), its 20 crops ../shared/data/endo_crops_240x320.npy and the 53 real da Vinci cholecystectomy
# stills of ../shared/data/textures/. Each pair is one real image twice (a still camera) under the same synthetic
# homography, flips, shading and photometric augmentation as the synthetic stills (docs/estimator.md, "Real
# textures in training"). Paths are relative to the repository root: run it from there, with or without a DB:
#   endomotion train-estimator --preset real                 # textures only (the Makefile's `estimator-real`)
#   endomotion train-estimator DB --preset real              # + the DB's still segments, texture_share of each batch
# Other sources: --textures PATH [PATH ...] replaces the list (folders, images, .npy stacks, videos).
_base_: shading
init_weights: src/endomotion/weights/estimator_default.pt
textures:
  - ../shared/data/endo.mp4
  - ../shared/data/endo_crops_240x320.npy
  - ../shared/data/textures
# texture_share (0.5: with a DB, half of each batch real stills), camera_prior 0.5, camera_shading 0.7 and
# 300 steps per epoch come from the base and the defaults
epochs: 4             # 1200 steps in all
lr: 1.0e-4           # a gentle fine-tune of a trained network
lr_step: 2
seed: 3
out_dir: runs/estimator_real
