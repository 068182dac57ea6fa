"""Annotating a plain robot dataset with reasoning intervals and their content (paper Sec. 3.2):
stage 1 places the intervals (:mod:`onetwovla.annotate.intervals`), stage 2 writes their reasoning
(:mod:`onetwovla.annotate.assemble`), :mod:`onetwovla.annotate.dataset` runs both over a LeRobot
folder and exports ``cot.json``."""
