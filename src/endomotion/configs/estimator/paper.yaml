# The paper's estimator (Huber et al. 2022): ResNet-34 on two stacked 240x320 frames, rho = 48 px, crops from
# 306x408, 50 epochs of 1000 steps, lr 1e-4 halved every 20 epochs: EstimatorTrainConfig's defaults, but for
# the batch and the machinery. Meant for a GPU: `endomotion train-estimator DB --preset paper`.
batch_size: 64
num_workers: 8
