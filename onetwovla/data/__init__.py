"""Data layer: reasoning content, prompts, tokenizer, interval annotations, supervision rules,
LeRobot storage and training samples (paper Sec. 3.2 and appendix "Robot Data Intervals").

Modules: ``keys`` (batch schema), ``reasoning``, ``prompt``, ``tokenizer``, ``annotation``,
``supervision``, ``storage``, ``samples``, ``synthetic`` (fixtures for tests and benchmarks).
"""
