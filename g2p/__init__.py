"""g2p: the Goal2Pixel experiment suite (navigable-pixel VLN-CE)."""

__version__ = "0.1.0"
