"""Shared fixtures of the DSP tests: validated shipped profiles, loaded once."""

from __future__ import annotations

from functools import cache

from onboard_agent.radar.profile import Profile, available_profiles, load_profile

PROFILES = available_profiles()


@cache
def profile(name: str) -> Profile:
    return load_profile(name)
