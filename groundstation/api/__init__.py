"""HTTP and WebSocket API of the ground station (one router per resource in ``routes``)."""
