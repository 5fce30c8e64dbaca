# ColonAdapter (RA-L 2025): DUSt3R 512/DPT run at 224x224, adapted with LoRA + the Detail Restoration Module
# and the self-supervised objective, on SimCol3D. Paths come from the command line or the environment:
#   GEOADAPT_DUST3R_WEIGHTS=DUSt3R_ViTLarge_BaseDecoder_512_dpt.pth GEOADAPT_SIMCOL3D_ROOT=/data/SimCol3D \
#   geoadapt train colonadapter [adapters.drm.encoder_weights=resnet18.pth] [key=value ...]
# Every key: docs/reference/recipes.md. Official settings: shared notes colonadapter-official.md section 6.
backbone:
  name: dust3r_vitl_512_dpt
  pretrained: ${GEOADAPT_DUST3R_WEIGHTS}
  freeze: true
adapters:
  - lora: {rank: 16, alpha: 1.0, dropout: 0.1, targets: colonadapter}
  - drm: {layers: 5, encoder: resnet18, fusion: zero_conv}
objective:
  name: colonadapter
  lambda_conf: 0.9
  lambda_photo: 0.1
  beta: 0.2
  lambda_flow: 0.1
  lambda_pose: 1.0
  lambda_focal: 0.1
  depth_smoothness: 1.0e-4
  appearance_constraint: 0.01
  appearance_smoothness: 0.01
  flow_smoothness: 1.0e-3
  scales: 4
data:
  name: simcol3d
  root: ${GEOADAPT_SIMCOL3D_ROOT}
  split: train_colon1     # SyntheticColon I without its test sequences S5 S10 S15 (docs/data.md), as the paper
  val_split: null          # the official run validates nothing; test_colon1 gives depth metrics on the test part
  size: [224, 224]         # resized without crop, as the official loader does (SimCol frames are square)
  offsets: [-1, 0, 1]      # frames t-1, t, t+1; the backbone sees the pair (t, t+1) in both orders
  stride: 1
  flip_probability: 0.5    # horizontal flip of all frames; colour jitter is off in the official code
train:
  optimizer: adam          # Adam, no weight decay, no warm-up (official)
  lr: 1.0e-4               # the "main" phase: LoRA, DRM, appearance and pose nets
  phase_lr: {flow: 1.0e-4} # the flow net's own optimiser
  schedule: {name: step, step_size: 20, unit: epoch, gamma: 0.5}
  epochs: 40
  batch_size: 8
  precision: auto          # bf16 autocast on CUDA
  # The official run starts from a flow net trained beforehand on the same video; this stage does that here.
  # Its length is not published: 5 epochs of the flow phase alone is our choice.
  warmup_stage: {phases: [flow], epochs: 5}
  checkpoint_every: 1000
  seed: 0
eval:
  protocol: all
  max_depth: 150.0         # SimCol3D evaluation cap (mm), as in the paper's protocol
