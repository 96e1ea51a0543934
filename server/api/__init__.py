"""HTTP and WebSocket routes (thin: the services hold the logic)."""
