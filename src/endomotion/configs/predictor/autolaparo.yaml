# The paper's AutoLaparo setting: 50 epochs, batch 64, Adam lr 1e-4 halved at epoch 35 (otherwise as Cholec80;
# the same numbers as HeiChole's, kept separate so that tuning one dataset's preset leaves the other alone).
_base_: cholec80
epochs: 50
lr: 1.0e-4
milestones: [35]
