# Supervised pretraining of the small DUSt3R-style model `dust3r_mini` (128x128, patch 16: an 8x8 token grid) the
# way DUSt3R was trained: the confidence-aware 3D regression loss (conf_regr3d) on pairs of views of generic
# synthetic scenes (open, diffusely lit, richly textured). Render the scenes first, then train:
#   geoadapt data synth-scenes $GEOADAPT_SCENES_ROOT --scenes 400 --views 2 --size 128 --seed 0
#   geoadapt train pretrain_mini --out runs/pretrain_mini
# The whole backbone trains (no adapters); the result is runs/pretrain_mini/backbone.safetensors.
backbone:
  name: dust3r_mini
  pretrained: null
  freeze: false
adapters: []
objective:
  name: conf_regr3d
  alpha: 0.2               # weight of -log C (DUSt3R)
data:
  name: synthetic_scenes
  root: ${GEOADAPT_SCENES_ROOT}
  split: all
  val_split: null          # name held-out scene folders (e.g. [scene_0398, scene_0399]) to get depth metrics
  offsets: [0, 1]          # the two views of a scene
  size: [128, 128]
  flip_probability: 0.5
train:
  optimizer: adamw         # as DUSt3R's own training: AdamW, betas (0.9, 0.95), cosine with linear warm-up
  lr: 3.0e-4
  betas: [0.9, 0.95]
  weight_decay: 0.05
  schedule: {name: cosine, warmup_steps: 200, min_lr_ratio: 0.01}
  steps: 6000
  batch_size: 8
  grad_clip: 1.0
  checkpoint_every: 500
  log_every: 20
  seed: 0
eval:
  protocol: depth
