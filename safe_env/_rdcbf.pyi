"""Type stubs of the native module safe_env._rdcbf (checked by mypy.stubtest in the tests)."""

__version__: str
