# colonadapter_tiny on the tiny pi3 preset (random weights, 56 px: a multiple of π³'s patch 14): trains on a CPU in a minute;
# CI runs it (tests/train/test_colonadapter_families.py) on the rendered synthetic colon set at
# GEOADAPT_SYNTH_COLON_ROOT, as colonadapter_tiny.
base: colonadapter
backbone:
  name: pi3_tiny
  pretrained: null
adapters:
  - lora: {rank: 4, alpha: 1.0, dropout: 0.0, targets: colonadapter}
  - drm: {layers: 2, encoder: test_resnet, fusion: zero_conv}
objective:
  scales: 1
  flow_net_options: {encoder: {encoder: test_resnet}}
  appearance_net_options: {encoder: {encoder: test_resnet}}
  pose_net_options: {encoder: {encoder: test_resnet}}
data:
  name: simcol3d
  root: ${GEOADAPT_SYNTH_COLON_ROOT}
  split: [S1, S2]
  val_split: [S5]
  size: [56, 56]
train:
  epochs: null
  steps: 20
  batch_size: 2
  warmup_stage: {phases: [flow], steps: 2, epochs: null}
  schedule: {name: constant}
  checkpoint_every: 20
  val_every: 20
  log_every: 5
  lr: 1.0e-3
  phase_lr: {flow: 1.0e-3}
eval:
  protocol: depth
  max_depth: null
  val_batches: 2
