# Small enough for 2 CPU cores (the embedded demo): ResNet-18 at 48x64 that also sees the recall motions
# (history: ours, not the paper's; docs/prediction.md) and corrects the best simple baseline's extrapolation of
# them (residual, below), targets from the offline motion table (conjugated exactly through the geometric
# augmentation: no estimator pass per step), all sequences drawn alike, after a history warm start (below). About 2 CPU minutes; see
# docs/prediction.md for longer runs.
# The rest (N = 14, M = 1, dn = dc = 5, lambda = 0.1, Adam, the geometric augmentation) are the defaults.
# 48x64 rather than 96x128: a training step costs 0.5 instead of 1.2 s on a 2-core Xeon, and at a fixed budget
# more steps beat more pixels (seed 1, as deployed, anchors vs Taylor O(1): 96x128 x 12 epochs -36 %, 48x64 x 24
# epochs -39 %, 48x64 x 36 epochs -42 %; docs/prediction.md); the live assistant's predictor pass shrinks alike.
# Photometric augmentation without the hue jitter and the fog: on 2 CPU cores kornia's HSV round trip and plasma
# took ~60 % of a training step at 96x128 (1.02 s of the jitter's 1.02 vs 0.39 s without them, batch 16), and the
# synthetic world has neither hue shifts nor haze.
backbone: resnet18
input_size: [48, 64]
history: true
# predict a correction to the best simple baseline of the training motions (residual: auto, prediction/residual.py):
# on the hand-held camera of the demo's world (and on real footage) that is a damped repeat-last (AR(1), a ~ 0.36),
# not Taylor O(1), the worst start there. Before the human world: residual 1 (Taylor O(1)).
residual: auto
# every training sequence drawn alike (the paper's importance sampling, `weighted`, draws the moving ones 5x as
# often and teaches the model to invent motion where the camera is still). On seed 1 of the human world, the
# tuning seed, as deployed, vs the best baseline (docs/real-motion.md): weighted + Taylor O(1) start -1.1 % on
# anchors / +35.4 % on all; weighted + auto -0.3 % / +14.9 %; uniform + auto -3.3 % / +5.3 %.
sampler: uniform
samples_per_epoch: 160
targets: table
# History warm start (prediction/history_fit.py): the history MLP and the head are first fitted on the training
# videos' motions alone, 2000 steps of 64 sequences (~30 s, no frames read), then the whole network trains on the
# frames for 12 short epochs at a low rate, starting from that fit. Before (36 epochs at 1e-3 from the residual
# start, ~5 min) the history path saw too few sequences: seed 4 (4 training videos), as deployed, anchors vs Taylor
# O(1): -37 % before, -42 % fit + 12 epochs at 1e-4, -22 % fit + 36 epochs at 1e-3 (the image branch, trained on 4
# scenes, overfits them); with the demo's 8 training videos -46.5 %; docs/prediction.md, "History warm start".
history_fit_steps: 2000
epochs: 12
batch_size: 16
lr: 1.0e-4
milestones: []
val_every: 4
# last.ckpt with each validation, not every epoch (a save of the weights and Adam state took ~0.7 s, 5 % of an epoch)
checkpoint_every: 4
num_workers: 2
precision: "32"
photometric:
  hue: 0.0
  fog_p: 0.0
