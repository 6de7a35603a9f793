# The paper's Cholec80 setting (Huber et al. 2023): N = 14 recall + M = 1 preview frames, dn = dc = 5,
# anchors only, 80 epochs, batch 64, Adam lr 2.5e-5 halved at epochs 50 and 75, lambda = 0.1. These are the
# defaults of PredictorTrainConfig (src/endomotion/prediction/config.py); only the machinery differs here.
num_workers: 8
