"""What an evaluation shows people: per-job extras the worker stores (red-light crossings, shield levels,
per-stage latency samples, the chain claims of every LLM call, optionally a compact trace for animations),
the tables of report.md, reasoning faithfulness, and a static HTML report with plots and per-scenario pages.

`align2act report DIR` and `align2act evaluate --render` are the command lines over it. Importing the package
is cheap: matplotlib is imported by the modules that draw.
"""
