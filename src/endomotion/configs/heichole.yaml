# The paper's HeiChole setting: 50 epochs, batch 64, Adam lr 1e-4 halved at epoch 35.
backbone: resnet34
recall: 14
preview: 1
dn: 5
dc: 5
sampler: anchors
targets: online
lam: 0.1
epochs: 50
batch_size: 64
optimizer: adam
lr: 1.0e-4
milestones: [35]
gamma: 0.5
num_workers: 8
