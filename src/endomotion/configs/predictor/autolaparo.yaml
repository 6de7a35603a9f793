# The paper's AutoLaparo setting: 50 epochs, batch 64, Adam lr 1e-4 halved at epoch 35, i.e. the HeiChole one.
_base_: heichole
