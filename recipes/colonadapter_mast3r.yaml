# The ColonAdapter adaptation (LoRA + DRM + the self-supervised objective) on MASt3R (metric 512 catmlp+dpt),
# run at 224x224 like the DUSt3R recipe. GEOADAPT_MAST3R_WEIGHTS:
# MASt3R_ViTLarge_BaseDecoder_512_catmlpdpt_metric.pth (its args.model describes the architecture).
# LoRA and DRM sit where they sit on DUSt3R; the descriptor head is frozen with the rest of the base model.
base: colonadapter
backbone:
  name: mast3r_vitl_512_catmlpdpt_metric
  pretrained: ${GEOADAPT_MAST3R_WEIGHTS}
