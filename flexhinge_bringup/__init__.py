"""The application layer: the rig graph brought up from one params file, and the experiment.

The only package that imports all the others; nothing imports it.
"""
