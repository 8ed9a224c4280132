"""The engine: the model's parameters, the numerical options (numerics), geometry, the Simulation that drives the Fortran
kernels, and the stability bound on dt.  Everything above it (store, analysis,
ensemble, plot, studies) points down to it; it points only to the kernels
(and to pyflow.schema, the rules its records declare)."""
