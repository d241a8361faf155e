"""The contract between the plant and the controller sides, and nothing else: what crosses the
channel between them and what the channel does to it (noise, saturation)."""
