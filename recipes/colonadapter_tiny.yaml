# ColonAdapter on a tiny DUSt3R-style backbone and rendered synthetic colon data: trains on a CPU in minutes.
# CI runs it; `geoadapt train colonadapter_tiny` needs no data or weights.
base: colonadapter
backbone:
  name: dust3r_tiny
  pretrained: null
adapters:
  - lora: {rank: 4, alpha: 1.0, dropout: 0.0, targets: colonadapter}
  - drm: {layers: 2, encoder: resnet18, fusion: zero_conv}
objective:
  scales: 1
data:
  name: synthetic_colon
  root: null
  split: train
  val_split: val
  image_size: [64, 64]
train:
  epochs: null
  steps: 40
  batch_size: 2
  warmup_stage: {phases: [flow], steps: 5, epochs: null}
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
