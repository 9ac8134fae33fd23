"""What a person looks at: the report's figures computed (:mod:`~pqsr.report.figures`) and
drawn (:mod:`~pqsr.report.plots`), an evaluation written as JSON, CSV, PNG and HTML
(:mod:`~pqsr.report.evaluation_report`), and one scene's results as JSON with a picture
(:mod:`~pqsr.report.scene_outputs`).
"""
