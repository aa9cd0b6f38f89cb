"""One router per resource: auth, vehicles, agent, profiles, missions, recordings, viz."""
