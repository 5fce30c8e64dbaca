# The rows of benchmarks/colon_synth.py: each row is a list of recipe overrides (`key.sub=value`, as
# `geoadapt train` takes them) applied to `colonadapter_demo`; `null` evaluates the bundled model untrained.
# The command line's `--set` overrides come after a row's, so they apply to every row.

no_adaptation: null

# LoRA only (no DRM), the confidence-weighted photometric loss without the geometry consistency.
photo_only:
  - &lora_only "adapters=[{lora: {rank: 8, alpha: 16.0, dropout: 0.0, targets: colonadapter}}]"
  - objective.lambda_flow=0.0
  - objective.lambda_pose=0.0

# LoRA only, with the geometry consistency: the LoRA-only baseline.
photo_geometry:
  - *lora_only

drm_no_geometry:
  - objective.lambda_flow=0.0
  - objective.lambda_pose=0.0

# The official code's plain centre-frame photometric term takes the confidence-weighted term's place.
drm_geometry_no_confidence:
  - objective.lambda_conf=0.0
  - objective.lambda_photo_centre=1.0

# LoRA + DRM (zero_conv fusion) + the whole objective: the paper's method.
full: []

fusion_cbam:
  - adapters.drm.fusion=cbam

fusion_feature_exchange:
  - adapters.drm.fusion=feature_exchange

# Not rows of the paper. The full method warping with the true intrinsics instead of the Weiszfeld focal: what
# the focal estimate costs.
full_known_intrinsics:
  - objective.known_intrinsics=true

# LoRA + DRM trained on the training sequences' ground-truth depth and poses with the loss the bundled model was
# pretrained with (recipes/pretrain_mini.yaml), on pairs: what these adapters reach when the signal is perfect.
supervised_ceiling:
  - "objective={name: conf_regr3d, alpha: 0.5}"
  - "data.offsets=[0, 1]"
  - data.both_orders=true
  - train.warmup_stage=null
  - "train.phase_lr={}"
