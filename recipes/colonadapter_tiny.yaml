# ColonAdapter on a tiny DUSt3R-style backbone and rendered synthetic colon data: trains on a CPU in minutes.
# CI runs it. No weights needed; the data is a small synthetic colon set in the SimCol3D layout (sequences S1, S2
# for training and S5 for validation), rendered with geoadapt.data.synthetic.render_colon_sequence and
# geoadapt.data.write_simcol_sequence (tests/train/test_colonadapter_tiny.py does it), at GEOADAPT_SYNTH_COLON_ROOT.
base: colonadapter
backbone:
  name: dust3r_tiny
  pretrained: null
adapters:
  - lora: {rank: 4, alpha: 1.0, dropout: 0.0, targets: colonadapter}
  - drm: {layers: 2, encoder: test_resnet, fusion: zero_conv}   # timm's tiny ResNet: same levels, fewer channels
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
  size: [64, 64]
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
