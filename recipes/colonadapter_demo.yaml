# ColonAdapter on the bundled pretrained `dust3r_mini` (128 px, 8x8 tokens), sized for `geoadapt demo` on a CPU:
# LoRA + DRM + the full self-supervised objective, on small rendered synthetic colon sequences (SimCol3D layout).
# `geoadapt demo` renders the data and sets the root; by hand:
#   geoadapt train colonadapter_demo data.root=PATH data.split=[S1,S2,S3]
base: colonadapter
backbone:
  name: dust3r_mini
  pretrained: bundled
  freeze: true
adapters:
  - lora: {rank: 8, alpha: 16.0, dropout: 0.0, targets: colonadapter}   # alpha and steps: chosen on S6, S7
  - drm: {layers: 3, encoder: resnet18, fusion: zero_conv}
objective:
  scales: 2
  # The auxiliary nets (flow, appearance, pose) get timm's tiny ResNet so a CPU step takes seconds; they only
  # serve the training losses. The DRM keeps ResNet-18, as in the paper.
  flow_net_options: {encoder: {encoder: test_resnet}}
  appearance_net_options: {encoder: {encoder: test_resnet}}
  pose_net_options: {encoder: {encoder: test_resnet}}
data:
  name: simcol3d
  root: ${GEOADAPT_DEMO_COLON_ROOT}
  split: [S1, S2, S3]
  val_split: null
  size: [128, 128]
train:
  optimizer: adam
  lr: 5.0e-4
  phase_lr: {flow: 5.0e-4}
  schedule: {name: constant}
  epochs: null
  steps: 120              # chosen on the validation sequences S6, S7, never on the test ones
  batch_size: 2
  warmup_stage: {phases: [flow], steps: 10, epochs: null}
  checkpoint_every: 30
  log_every: 5
  precision: auto
  seed: 0
eval:
  protocol: all
  max_depth: null
