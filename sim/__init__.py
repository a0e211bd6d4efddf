"""The simulator: pymunk worlds, laser robots with controlled noise, exploration, true maps.

Imports only ``mapping`` among gridmerge's layers.
"""
