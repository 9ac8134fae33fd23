"""Object search: where an object of a class is likely to be on a table, as a map over the
table top (:mod:`~pqsr.search.maps`).
"""
