"""Simulated office desks seen through a Kinect V2 (:mod:`~pqsr.sim.desks`) and the demo that
runs the paper's experiment on them (:mod:`~pqsr.sim.demo`).
"""
