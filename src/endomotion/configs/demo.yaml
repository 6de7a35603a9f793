# Small enough for 2 CPU cores (the embedded demo): ResNet-18 at 96x128 that also sees the recall motions
# (history: ours, not the paper's; docs/prediction.md), targets from the offline motion table (conjugated
# exactly through the geometric augmentation: no estimator pass per step), all sequences with anchors
# drawn 5x as often. A few CPU minutes; see docs/prediction.md for longer runs.
backbone: resnet18
input_size: [96, 128]
history: true
recall: 14
preview: 1
dn: 5
dc: 5
sampler: weighted
anchor_weight: 5.0
samples_per_epoch: 160
targets: table
lam: 0.1
epochs: 12
batch_size: 16
optimizer: adam
lr: 1.0e-3
milestones: [9]
gamma: 0.3
val_every: 4
num_workers: 2
precision: "32"
geometric: {hflip: 0.5, vflip: 0.5, rotate_p: 0.2, rotate_deg: 90.0}
