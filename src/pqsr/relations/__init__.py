"""The paper's spatial knowledge: the seven qualitative relations (Eq. 8-14,
:mod:`~pqsr.relations.qualitative`), the learned ``f(r, a, b)`` (Eq. 15,
:mod:`~pqsr.relations.knowledge`), potential fields and field intensity (Eq. 6-7,
:mod:`~pqsr.relations.fields`), and metric placement on the table
(:mod:`~pqsr.relations.placement`).
"""
