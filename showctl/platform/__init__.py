"""Platform profiles (Bebop 2 first): limits, gains and the dynamic model."""

from showctl.platform.profile import PROFILES, PlatformProfile, load_profile

__all__ = ["PROFILES", "PlatformProfile", "load_profile"]
