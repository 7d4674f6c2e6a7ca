"""How well a model does: metrics, baselines, the evaluator (``evaluate``), its reports and its figures
(``render``)."""
