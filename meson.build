project(
  'pyflow',
  'c', 'fortran',
  version: '0.1.0',
  license: 'MIT',
  meson_version: '>= 1.1',
  # release optimisation by default (-O3, NDEBUG); float64 throughout, no fast-math
  default_options: ['buildtype=release', 'b_ndebug=if-release', 'warning_level=1'],
)

py = import('python').find_installation(pure: false)
py_dep = py.dependency()

# -march=native only on request: cluster login and compute nodes differ
if get_option('native')
  add_project_arguments('-march=native', language: ['fortran', 'c'])
endif

# numpy's headers as paths relative to the source dir: meson refuses absolute paths
# into the source tree, where a venv (./.venv) may hold numpy
incdirs = run_command(py, ['-c',
  'import os, sys, numpy, numpy.f2py; r = lambda p: os.path.relpath(p, sys.argv[1]); ' +
  'print(r(numpy.get_include())); print(r(numpy.f2py.get_include()))',
  meson.current_source_dir()], check: true).stdout().strip().split('\n')
incdir_numpy = incdirs[0]
incdir_f2py = incdirs[1]
inc_np = include_directories(incdir_numpy, incdir_f2py)

kernel_sources = files('fortran/layout.f90', 'fortran/cells.f90', 'fortran/forces.f90',
                       'fortran/friction.f90', 'fortran/integrate.f90')

# Python sees only the entry points pyflow/engine/kernels.py calls (and
# sweep_order_ranks, rows_of_contacts and list_reach, for the tests); their sizes and
# scratch arrays are hidden by the !f2py lines beside each declaration.  The modules'
# public parameters (fortran/layout.f90's constants) are attributes of the modules,
# whatever the list.
kernel_entry_points = ['wrap_x', 'build_list', 'sample_state',
                       'friction_velocities', 'extrapolate', 'sweep_order_ranks',
                       'rows_of_contacts', 'list_reach', 'run_steps']

# the kernels take their kinds from iso_fortran_env: fortran/.f2py_f2cmap gives f2py
# their C types, and fortran/f2py_wrap.py runs f2py and adds the use statement its
# Fortran wrappers lack
f2py_wrap = files('fortran/f2py_wrap.py')
f2cmap = files('fortran/.f2py_f2cmap')
kernels_wrapper = custom_target(
  'kernels-f2py',
  input: kernel_sources,
  output: ['_kernelsmodule.c', '_kernels-f2pywrappers2.f90'],
  command: [py, f2py_wrap, '@INPUT@', '-m', '_kernels', '--lower', '--f2cmap', f2cmap,
            '--build-dir', '@OUTDIR@', 'only:'] + kernel_entry_points + [':'],
  depend_files: [f2py_wrap, f2cmap],
)

py.extension_module(
  '_kernels',
  [kernel_sources, kernels_wrapper, incdir_f2py / 'fortranobject.c'],
  include_directories: inc_np,
  dependencies: py_dep,
  install: true,
  subdir: 'pyflow',
)

# record how the kernels were compiled, for the provenance of every output file
fc = meson.get_compiler('fortran')
buildinfo = configuration_data()
buildinfo.set_quoted('FC', fc.get_id() + ' ' + fc.version())
buildinfo.set_quoted('BUILDTYPE', get_option('buildtype'))
buildinfo.set_quoted('NATIVE', get_option('native').to_string())
buildinfo.set_quoted('OPTIMIZATION', get_option('optimization'))
buildinfo.set_quoted('FFLAGS', ' '.join(get_option('fortran_args')
                     + (get_option('native') ? ['-march=native'] : [])))
# the commit the package was built from, for `pyflow --version` of a non-editable
# install (an editable one asks git at run time: its build may predate the commit)
git = run_command('git', '-C', meson.current_source_dir(), 'rev-parse', 'HEAD', check: false)
buildinfo.set_quoted('GIT_COMMIT', git.returncode() == 0 ? git.stdout().strip() : 'unknown')
configure_file(
  input: 'pyflow/_buildinfo.py.in',
  output: '_buildinfo.py',
  configuration: buildinfo,
  install: true,
  install_dir: py.get_install_dir() / 'pyflow',
)

subdir('pyflow')
