"""nuPlan's closed-loop (CLS) and open-loop (OLS) metrics over a recorded SimulationHistory (DESIGN §7).

`evaluate(history, scenario) -> ScenarioMetrics` scores one scenario; `aggregate(list)` the set.
Each metric family has its own module with a pure function over arrays and one over (history, scenario).
"""

from .engine import evaluate
from .scores import ScenarioMetrics, aggregate, cls_score, ols_score

__all__ = ["ScenarioMetrics", "aggregate", "cls_score", "evaluate", "ols_score"]
