"""Distance queries between segments and obstacle primitives (filled in by the geometry work)."""

__all__: list[str] = []
