"""What a person looks at: the report's figures computed (:mod:`~pqsr.report.figures`), drawn
(:mod:`~pqsr.report.plots`), and written as JSON, PNG and HTML (:mod:`~pqsr.report.writers`).
"""
