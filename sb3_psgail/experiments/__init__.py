"""Experiment runners built on the algorithms: seed sweeps over Ray."""
