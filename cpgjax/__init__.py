"""cpgjax."""
