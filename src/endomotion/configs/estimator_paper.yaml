# The paper's estimator (Huber et al. 2022): ResNet-34 on two stacked 240x320 frames, rho = 48 px,
# crops from 306x408. Meant for a GPU: `endomotion train-estimator DB --preset estimator_paper`.
backbone: resnet34
input_size: [240, 320]
rho: 48.0
batch_size: 64
epochs: 50
steps_per_epoch: 1000
lr: 1.0e-4
lr_step: 20
lr_gamma: 0.5
precision: auto
num_workers: 8
