"""Segments -> features -> class distributions: per-object features
(:mod:`~pqsr.perception.features`), a segmented cloud as a scene with features
(:mod:`~pqsr.perception.segmented_cloud`), the feature-based classifier of Eq. 1
(:mod:`~pqsr.perception.classifier`), and the front ends that turn a labelled scene into what a
model sees (:mod:`~pqsr.perception.front_ends`).
"""
