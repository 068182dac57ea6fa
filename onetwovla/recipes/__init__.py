"""Hydra recipes shipped with the package (task/ and method/ files, main and reproduce studies)."""
