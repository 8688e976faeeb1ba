# The full Align2Act pipeline: LLM proposal -> shield -> MPC, every setting as the dataclass defaults in
# align2act/pipeline/config.py (a config file holds only what differs from them).
