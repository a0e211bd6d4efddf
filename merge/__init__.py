"""Merging: alignment (given or estimated) and the merge rules, for two or more maps.

Imports ``mapping`` and ``quality`` only.
"""
