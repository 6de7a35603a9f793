# Small enough for 2 CPU cores (the embedded demo): ResNet-18 at 96x128 that also sees the recall motions
# (history: ours, not the paper's; docs/prediction.md) and corrects their Taylor O(1) extrapolation
# (residual), targets from the offline motion table (conjugated exactly through the geometric
# augmentation: no estimator pass per step), all sequences with anchors
# drawn 5x as often (anchor_weight's default). A few CPU minutes; see docs/prediction.md for longer runs.
# The rest (N = 14, M = 1, dn = dc = 5, lambda = 0.1, Adam, the geometric augmentation) are the defaults.
# Photometric augmentation without the hue jitter and the fog: on 2 CPU cores kornia's HSV round trip and plasma
# took ~60 % of a training step (benchmarks/photometric.py), and the synthetic world has neither hue shifts nor haze.
backbone: resnet18
input_size: [96, 128]
history: true
# predict a correction to Taylor O(1) of the recall motions: starts at that baseline instead of at "no motion"
residual: 1
sampler: weighted
samples_per_epoch: 160
targets: table
epochs: 12
batch_size: 16
lr: 1.0e-3
milestones: [9]
gamma: 0.3
val_every: 4
num_workers: 2
precision: "32"
photometric:
  hue: 0.0
  fog_p: 0.0
