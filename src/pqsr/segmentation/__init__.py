"""Cloud -> segments: the support plane and table frame (:mod:`~pqsr.segmentation.plane`), the
objects above it (:mod:`~pqsr.segmentation.objects`, with the image-grid parts of
:mod:`~pqsr.segmentation.surfaces`), and how well a segmentation matches labelled points
(:mod:`~pqsr.segmentation.scoring`).
"""
