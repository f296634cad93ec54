"""Scoring, the core of the kit: the official metrics, ``evaluate``, breakdowns,
reference predictors and labels, paired comparisons. It may import submission/, data/
(the manifest schema) and the top-level modules; never torch."""
