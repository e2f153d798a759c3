"""Build of the optional C kernels (everything else is in pyproject.toml).

The extension is optional: where it cannot be compiled, the install goes on and c3dlazy
uses its numpy path, which is the reference either way (c3dlazy/_accel.py).
"""

from setuptools import Extension, setup

setup(ext_modules=[Extension("c3dlazy._kernels", ["c3dlazy/_kernels.c"], optional=True,
                             extra_compile_args=["-O3", "-std=c99"])])
