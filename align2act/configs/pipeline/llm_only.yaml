# Ablation: the raw LLM trajectory, neither shield nor MPC (the paper's setting).
shield:
  enabled: false
mpc:
  enabled: false
