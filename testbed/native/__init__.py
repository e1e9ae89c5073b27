"""Native code of the package: the cached C compiler and the step-loop extension."""

from testbed.native.compiler import CompileError, cache_root, compile_shared

__all__ = ["CompileError", "cache_root", "compile_shared"]
