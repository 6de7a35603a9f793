# The paper's Cholec80 setting (Huber et al. 2023): N = 14 recall + M = 1 preview frames, dn = dc = 5,
# anchors only, 80 epochs, batch 64, Adam lr 2.5e-5 halved at epochs 50 and 75, lambda = 0.1.
backbone: resnet34
recall: 14
preview: 1
dn: 5
dc: 5
sampler: anchors
targets: online
estimator: deep
lam: 0.1
lam_sign: -1.0
epochs: 80
batch_size: 64
optimizer: adam
lr: 2.5e-5
milestones: [50, 75]
gamma: 0.5
num_workers: 8
