# The first stage of pretraining `dust3r_mini`, as DUSt3R starts from CroCo: cross-view completion. 90 % of the
# first view's patches are painted grey and the model predicts their pixels from the second view, which it sees
# whole, so the decoders must learn to match the views. No ground truth is used. The second stage is
# `pretrain_mini` (the 3D regression) started from this stage's weights; how: docs/pretrain_mini.md.
#   geoadapt train pretrain_mini_croco data.root=runs/pretrain_data/scenes_5k --out runs/pretrain_croco
#   geoadapt train pretrain_mini data.root=runs/pretrain_data/scenes_5k \
#       backbone.pretrained=runs/pretrain_croco/backbone.safetensors --out runs/pretrain_mini
backbone:
  name: dust3r_mini
  pretrained: null
  freeze: false            # every weight trains (the heads get no gradient here: the regression trains them)
adapters: []
objective:
  name: cross_view_completion
  mask_ratio: 0.9          # CroCo's
  decoder_dim: 128         # dust3r_mini's dec_embed_dim
  patch_size: 16
  normalise_targets: true  # CroCo's norm_pix_loss
data:
  name: synthetic_scenes
  root: ${GEOADAPT_SCENES_ROOT}
  split: all
  val_split: null
  offsets: [0, 1]          # pairs of consecutive views of one scene: they overlap, as CroCo's pairs do
  both_orders: true
  size: [128, 128]
  flip_probability: 0.5
train:
  optimizer: adamw
  lr: 1.0e-3
  weight_decay: 0.05
  betas: [0.9, 0.95]       # CroCo's
  schedule: {name: cosine, warmup_steps: 40, min_lr_ratio: 0.02}
  steps: 1800
  batch_size: 8
  grad_clip: 1.0
  precision: auto
  checkpoint_every: 25
  log_every: 10
  seed: 0
eval:
  protocol: depth
