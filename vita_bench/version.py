"""The package version, in a module of its own: any layer may import it without importing the root
package (whose ``__init__`` imports the public API, and so the upper layers)."""

__version__ = "0.1.0"
