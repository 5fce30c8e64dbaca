# Only the flow net's warm-up stage of ColonAdapter, as its own run (the flow phase alone, on the same video).
# `colonadapter` already runs this stage first (train.warmup_stage); use this recipe to study the flow net alone.
base: colonadapter
train:
  phases: [flow]
  warmup_stage: null
  epochs: 5
  schedule: {name: constant}
