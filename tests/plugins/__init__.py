"""Test-only method plugins, registered by a sweep's ``plugins = ["tests.plugins.faulty"]``."""
