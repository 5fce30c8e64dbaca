# ColonAdapter (RA-L 2025): DUSt3R 512/DPT run at 224x224, adapted with LoRA + the Detail Restoration Module
# and the self-supervised objective, on SimCol3D. Paths come from the command line or the environment.
backbone:
  name: dust3r_vitl_512_dpt
  pretrained: ${GEOADAPT_DUST3R_WEIGHTS}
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
  split: train
  image_size: [224, 224]
  strides: [1]
train:
  optimizer: adam
  lr: 1.0e-4
  flow_lr: 1.0e-4
  schedule: {name: step, step_epochs: 20, gamma: 0.5}
  epochs: 40
  batch_size: 8
  seed: 0
eval:
  protocol: all
  max_depth: 150.0
