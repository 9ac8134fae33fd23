"""Distributions -> context: the learned context classifier (:mod:`~pqsr.context.classifier`),
gradient-boosted trees kept as arrays (:mod:`~pqsr.context.trees`), and labelling a whole
scene at once (:mod:`~pqsr.context.joint`).
"""
