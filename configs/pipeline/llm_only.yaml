# Ablation: the raw LLM trajectory, neither shield nor MPC (the paper's setting).
llm:
  enabled: true
shield: false
mpc: false
