# Small enough for 2 CPU cores (the embedded demo): ResNet-18 at 96x128, targets from the offline motion
# table (conjugated exactly through the geometric augmentation: no estimator pass per step), anchors only.
# A few CPU minutes show the pipeline end to end; they are far too few to learn the policy (see
# docs/prediction.md for what longer training gives).
backbone: resnet18
input_size: [96, 128]
recall: 14
preview: 1
dn: 5
dc: 5
sampler: anchors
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
