"""Errors that the command line turns into one clear line and a non-zero exit."""


class UsageError(Exception):
    """Bad input from the user: an unknown name, a bad value, a missing or corrupt file."""


class PluginError(UsageError):
    """A policy plugin failed to load, raised, or returned something of the wrong shape."""
