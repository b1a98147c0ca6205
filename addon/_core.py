"""Where the renderer comes from: a subpackage inside the packaged extension, or the checkout's
``restir_gi_core`` package when developing and testing (the repository root is on sys.path)."""
try:
    from . import restir_gi_core as core  # noqa: F401  (packaged extension)
except ImportError:
    import restir_gi_core as core  # noqa: F401  (development checkout)
