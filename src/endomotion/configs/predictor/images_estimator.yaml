# The paper's images-only model (history: false, the default: the predictor sees only the N = 14 recall frames)
# started from the shipped deep estimator's network instead of from scratch (init: estimator; docs/prediction.md,
# "Initialisation"): its first convolution looks at the last recall pair only and its last layer is the estimator's,
# so training starts at "repeat the last motion" (Taylor O(0)) instead of at "no motion", with a backbone that
# already measures camera motion. The shipped estimator is a ResNet-18 run at 120x160, so the predictor is too
# (another backbone is a ConfigError; another input size would start at the motion in the estimator's scale).
backbone: resnet18
input_size: [120, 160]
init: estimator
# weighted, not the paper's anchors: the estimator start already answers "no motion" on still sequences, and
# training on anchors only would teach it that the camera always moves (the images-only anchors run of
# docs/prediction.md is +460 % against O(1) on all sequences); anchors are still drawn 5x as often
# (anchor_weight), and samples_per_epoch sizes the CPU budget.
sampler: weighted
samples_per_epoch: 160
# the offline motion table's motions, conjugated through the augmentation: no estimator pass per step (CPU)
targets: table
# A CPU-sized schedule (a few CPU minutes on the demo DB, about the demo preset's budget: 8 x 160 sequences at
# 120x160 against its 12 x 160 at 96x128); a real benchmark overrides epochs (and milestones).
epochs: 8
batch_size: 16
# 1e-4: ten times below the from-scratch CPU preset's 1e-3 (demo). Adam moves every weight by about lr a step
# whatever its gradient, and a pretrained start is already at a good point: at 1e-3 the first steps would wash out
# the estimator's features before the head learns to use the other frames; from scratch there is nothing to keep.
lr: 1.0e-4
milestones: [6]
val_every: 4
num_workers: 2
precision: "32"
# as the demo preset: no hue jitter or fog (~60 % of a CPU step in kornia; the synthetic world has neither)
photometric:
  hue: 0.0
  fog_p: 0.0
