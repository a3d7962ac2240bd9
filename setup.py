"""The compiled loops: the integrator (sim/model/_kernel.pyx, installed as
sphbench.sim.model._kernel) and the analysis' loops, each beside the statistic it serves
(sphbench/analysis/_*.pyx). Every other setting is in pyproject.toml."""

from Cython.Build import cythonize
from setuptools import Extension, setup

# -O3 without -ffast-math: the sums keep IEEE order, so a run analysed twice, or on another
# machine, gives the same digits
FLAGS = ["-O3"]
ANALYSIS = ("_indexing", "_chronometry", "_outliers", "_stability", "_noise", "_rounding")
extensions = [
    Extension("sphbench.sim.model._kernel", ["sim/model/_kernel.pyx"], extra_compile_args=FLAGS),
    *(Extension(f"sphbench.analysis.{name}", [f"sphbench/analysis/{name}.pyx"],
                extra_compile_args=FLAGS) for name in ANALYSIS),
]

setup(ext_modules=cythonize(extensions, language_level=3, quiet=True))
