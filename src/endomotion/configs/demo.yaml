# Small enough for 2 CPU cores (the embedded demo): ResNet-18 at 96x128, targets from the offline motion
# table (conjugated exactly through the geometric augmentation, no estimator pass per step), anchors
# up-weighted rather than exclusive so the few minutes of training see static sequences too.
backbone: resnet18
input_size: [96, 128]
recall: 14
preview: 1
dn: 5
dc: 5
sampler: weighted
anchor_weight: 4.0
targets: table
lam: 0.1
epochs: 6
batch_size: 16
optimizer: adam
lr: 1.0e-3
milestones: [4]
gamma: 0.3
num_workers: 2
precision: "32"
geometric: {hflip: 0.5, vflip: 0.5, rotate_p: 0.2, rotate_deg: 90.0}
