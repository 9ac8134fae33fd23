"""Context -> labels, end to end: a cloud file to labelled objects
(:mod:`~pqsr.pipeline.recogniser`), a whole model trained from files
(:mod:`~pqsr.pipeline.training`), and many clouds or recordings in one run
(:mod:`~pqsr.pipeline.batch`).
"""
