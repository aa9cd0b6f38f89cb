"""Training and evaluation datasets generated from the radar simulator, and the visibility study."""
