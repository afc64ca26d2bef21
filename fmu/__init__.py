"""FMUs of the closed loop, the plant and the controller, from the same CasADi functions as the
simulation: FMI 2.0 and 3.0, Co-Simulation and Model Exchange, sampled (the 1 kHz digital
controller) or continuous timing; validation with FMPy, co-simulation, SSP export.

Modules
-------
inputs
    The package's arguments in the vocabulary of :mod:`flexdesign.schema` (kind, version,
    interface, timing, platforms, times, steps, tolerances) and their check.
model
    :class:`~flexdesign.fmu.model.FmuModel`: what an FMU contains (the generated Functions and the tables).
generate
    The generated parts: CasADi C, the variable table header, model and build descriptions.
build
    Compiling the binary from the shipped sources (``fmu/c``: core + FMI 2 / FMI 3 layer) and
    packing the archive.
export
    :func:`~flexdesign.fmu.export.export_kind` (``flexdesign export-fmu``) and
    :func:`~flexdesign.fmu.export.export_fmu` (any continuous-time system).
reference
    The in-process runs each variant is compared with.
validate
    FMPy validation, simulation and comparison with the in-process model.
cosim
    Co-simulation masters: Co-Simulation FMUs (Gauss-Seidel / Jacobi), Model Exchange (RK4).
ssp
    SSP export of the plant and controller with their wiring and parameters.
instance
    Thin FMPy wrappers used by the package's drivers.
stress
    Instantiate/simulate/free cycles with a resident-memory record; instances side by side.
archive
    Safe reading and atomic writing of FMU archives.
errors
    Exceptions of the package.

Submodules are imported on demand (``from flexdesign.fmu.export import export_kind``) so that importing
:mod:`fmu` stays cheap.
"""

__all__: list[str] = []
