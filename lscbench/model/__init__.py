"""The model layer (system-model.md): the physics once, on numpy arrays or torch tensors.

scenario (constants and presets), channel, signal, mobility, constraints, reward and the episode record. It knows
no method and no harness.
"""
