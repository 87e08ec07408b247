"""pytest plugin (entry point ``pytest11``): fixtures for HIL tests. Imports stay lazy."""
