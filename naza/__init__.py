"""naza package."""
