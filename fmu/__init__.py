"""FMI 3.0 export of the flexdesign systems with CasADi, validation and co-simulation with FMPy.

Modules
-------
export
    :func:`~fmu.export.export_fmu` (any :class:`~flexdesign.system.SymbolicSystem` -> FMU) and
    :func:`~fmu.export.export_kind` (``closed-loop``, ``plant``, ``controller``).
guard
    Generated range/finiteness checks hooked into CasADi's FMI wrapper.
model_description
    Repair of CasADi's ``modelDescription.xml`` so that FMPy's validator finds no problem.
validate
    FMPy validation, simulation and comparison with the in-process model.
cosim
    Fixed-step master coupling the plant and controller FMUs.
instance
    Thin FMPy FMI 3 Model Exchange wrapper used by the fixed-step drivers.
stress
    Instantiate/simulate/free cycles with a resident-memory record; instances side by side.
archive
    Safe reading and atomic writing of FMU archives.
errors
    Exceptions of the package.

Submodules are imported on demand (``from fmu.export import export_fmu``) so that importing
:mod:`fmu` stays cheap.
"""

__all__: list[str] = []
