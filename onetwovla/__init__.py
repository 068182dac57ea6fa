"""OneTwoVLA."""
