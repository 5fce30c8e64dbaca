# Supervised pretraining of the small bundled foundation model `dust3r_mini` (128 px, patch 16: 8x8 tokens),
# the way DUSt3R was trained: ConfLoss(Regr3D(L21, avg_dis), alpha) on pairs of generic textured scenes
# (open, diffusely lit, richly textured), from random weights, plus a cross-attention matching term that teaches
# the decoders where each token is in the other view (what a small model learns last from the regression alone). The result ships as
# `create_backbone("dust3r_mini", pretrained="bundled")`; how it was made: docs/pretrain_mini.md.
#   geoadapt data synth-scenes runs/pretrain_data/scenes_5k --scenes 5000 --views 3 --size 128 --seed 0
#   geoadapt train pretrain_mini data.root=runs/pretrain_data/scenes_5k --out runs/pretrain_mini
backbone:
  name: dust3r_mini
  pretrained: null
  freeze: false            # every weight trains: this is the pretraining itself
adapters: []
objective:
  name: conf_regr3d
  # DUSt3R's 0.2 suits its own errors, well below 0.2; this small model's normalised error stays near 0.3, and
  # with alpha 0.2 the confidence collapsed to its floor C = 1 everywhere (docs/pretrain_mini.md). The optimum
  # per pixel is C = alpha / error, so 0.5 keeps it above the floor where the model is good.
  alpha: 0.5
  match_weight: 0.25       # the first head of every cross-attention learns the true token correspondences
data:
  name: synthetic_scenes
  root: ${GEOADAPT_SCENES_ROOT}
  split: all
  val_split: null          # held-out scenes (other seeds) are scored after training, by benchmarks/domain_gap.py
  offsets: [0, 1]          # pairs of consecutive views of one scene
  both_orders: true
  size: [128, 128]
  flip_probability: 0.5
train:
  optimizer: adamw
  lr: 1.0e-3
  weight_decay: 0.05
  betas: [0.9, 0.95]
  schedule: {name: cosine, warmup_steps: 40, min_lr_ratio: 0.02}
  steps: 4500
  batch_size: 8
  grad_clip: 1.0
  precision: auto
  checkpoint_every: 25
  log_every: 10
  seed: 0
eval:
  protocol: depth
