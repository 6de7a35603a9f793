"""Small shared utilities (progress reporting, seeding)."""
