"""Honest evaluation: folds, metrics and runs of perception alone against perception with context
(:mod:`~pqsr.evaluation.runs`), simulated external detectors
(:mod:`~pqsr.evaluation.simulated_detectors`), the study over training data and noise
(:mod:`~pqsr.evaluation.model_study`) and the object-search study
(:mod:`~pqsr.evaluation.search_study`).
"""
