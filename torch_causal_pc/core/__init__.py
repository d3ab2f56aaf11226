"""Core values: variables, events and data rows, with their validation. Imports nothing above it."""
