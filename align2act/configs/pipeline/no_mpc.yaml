# Ablation: LLM + shield, the shield's trajectory resampled without smoothing.
mpc:
  enabled: false
