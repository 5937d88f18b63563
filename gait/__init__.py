"""gait package."""
