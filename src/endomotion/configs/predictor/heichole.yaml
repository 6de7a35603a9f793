# The paper's HeiChole setting: 50 epochs, batch 64, Adam lr 1e-4 halved at epoch 35 (otherwise as Cholec80).
_base_: cholec80
epochs: 50
lr: 1.0e-4
milestones: [35]
