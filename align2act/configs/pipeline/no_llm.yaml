# Ablation: the rule proposals replace the LLM (a strong rule-based baseline); shield and MPC on.
llm:
  enabled: false
