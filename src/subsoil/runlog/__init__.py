"""Crash-safe run logs (SQLite) and their export."""
