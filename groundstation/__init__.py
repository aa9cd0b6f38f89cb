"""BatMobility ground station: FastAPI server, telemetry hub, viser scene and rerun recorder."""
