# Ablation: LLM + shield, the shield's trajectory resampled without smoothing.
llm:
  enabled: true
shield: true
mpc: false
