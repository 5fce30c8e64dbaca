# The ColonAdapter adaptation (LoRA + DRM + the self-supervised objective) on VGGT-1B, run on pairs at 224x224
# (a multiple of VGGT's patch 14). GEOADAPT_VGGT_WEIGHTS: model.safetensors or the facebook/VGGT-1B folder.
base: colonadapter
backbone:
  name: vggt_1b
  pretrained: ${GEOADAPT_VGGT_WEIGHTS}
  gradient_checkpointing: true
