"""The data model and the small tools every stage uses: scenes and their objects
(:mod:`~pqsr.core.scene`), box geometry on a table (:mod:`~pqsr.core.geometry`), class names
(:mod:`~pqsr.core.classes`) and the one engine for parallel work (:mod:`~pqsr.core.parallel`).
"""
