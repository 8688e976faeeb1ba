"""Align2Act: an LLM motion planner with a rule shield and an MPC smoother, scored with nuPlan's semantics.

Importing this package does not import torch; only `align2act.llm` does, when it is used.
"""

__version__ = "0.1.0"
