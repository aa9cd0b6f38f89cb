"""The onboard agent runtime: composition, scheduling, profile switching, ground-station link."""
