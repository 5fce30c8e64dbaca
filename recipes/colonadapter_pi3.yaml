# The ColonAdapter adaptation (LoRA + DRM + the self-supervised objective) on π³ (yyfz233/Pi3), run on pairs at
# 224x224 (a multiple of π³'s patch 14). GEOADAPT_PI3_WEIGHTS: model.safetensors or the yyfz233/Pi3 folder.
# LoRA goes on the attention of the DINOv2 encoder and the alternating decoder; the DRM feeds the decoder's first
# five blocks. The cross-view point maps come from π³'s own poses and local points (points in view 0's frame).
base: colonadapter
backbone:
  name: pi3
  pretrained: ${GEOADAPT_PI3_WEIGHTS}
  gradient_checkpointing: true
