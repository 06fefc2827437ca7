"""Gymnasium as the reference: twin envs, state injection, evaluation, renders."""
