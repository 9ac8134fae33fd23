"""Complete recognition models (perception and context in one estimator): the shared base and
its file (:mod:`~pqsr.models.base`), the paper's model (:mod:`~pqsr.models.paper`), the learned
default (:mod:`~pqsr.models.learned`), the metric model (:mod:`~pqsr.models.metric`), and the
registry that makes and loads any of them by name (:mod:`~pqsr.models.registry`).
"""
