! The kernels' interface constants, defined once on the Fortran side: the status codes,
! the slots of the packed arrays the caller keeps between calls (ctr, est, mon) and of
! the model's parameters and switches (prm, sw), the measurement slots (meas) and the
! rows of a sample record.  pyflow/engine/kernels.py defines the same tables once on
! the Python side and compares them, name by name, with these parameters when it is
! imported (f2py exposes them as attributes of _kernels.pyflow_layout): every public
! parameter here must have its Python entry.
!
! Kinds: real64 and int64 of iso_fortran_env; the integer arrays numpy passes (int32)
! are integer(int32) in the entry points, and the default integer, int32 as well with
! gfortran, elsewhere (a build where they differ fails to compile at the first call:
! every routine is a module procedure, with an explicit interface).
module pyflow_layout
  use, intrinsic :: iso_fortran_env, only: int64
  implicit none
  private

  ! status codes (pyflow/engine/kernels.py Status holds the message of each)
  integer, parameter, public :: st_ok = 0, st_capacity = 1, st_nonfinite = 2, st_box = 3, &
    st_coincident = 4, st_obstacle_centre = 5, st_samples = 6, st_wall = 8, &
    st_obstacle = 9, st_energy_jump = 10, st_method = 11, st_layout = 12, st_range = 13, &
    st_cg = 14, st_friction_substep = 15

  ! meas(:): the measurements of one state (pyflow_forces)
  integer, parameter, public :: m_e_pair = 1, m_e_wall = 2, m_e_obs = 3, m_drag_x = 4, &
    m_drag_y = 5, m_sum_fx = 6, m_sum_fy = 7, m_f_max = 8, m_w_xx = 9, m_w_xy = 10, &
    m_w_yy = 11, m_contacts = 12, nmeas = 12

  ! samples(:, k): one sampled state; rows s_meas .. s_meas + nmeas - 1 hold meas(:);
  ! row s_cg_iters the friction solve's iterations per step since the previous sample
  integer, parameter, public :: s_step = 1, s_max_disp = 2, s_meas = 3, &
    s_cg_iters = 3 + nmeas, nsq = 3 + nmeas

  ! ctr(:) (int64): step count; step of the last sample (-1: none); build needed
  ! (0/1); builds so far; pairs in the current list; friction-solve iterations so far;
  ! that count at the last sample; friction velocity levels held in v (0 to 3); the
  ! fingerprint of the contacts of the last friction step (pyflow_friction
  ! contact_set_hash; -1: none); 1 if they differed from the step before's
  integer, parameter, public :: c_step = 1, c_sampled = 2, c_rebuild = 3, c_builds = 4, &
    c_pairs = 5, c_cg = 6, c_cg_mark = 7, c_vhist = 8, c_contact_hash = 9, &
    c_contact_jump = 10, nctr = 10

  ! est(:): energy of the previous sample (NaN: none); the skin in force when a Heun
  ! predictor outran a fresh list (0: the nominal skin); 1 while a build with that
  ! enlarged skin is pending
  integer, parameter, public :: e_energy = 1, e_skin = 2, e_pending = 3, nest = 3

  ! wrap_x and build_list refuse a coordinate 2^wrap_log2 periods or more from the box
  ! (status st_range): its period count would overflow a default integer
  integer, parameter, public :: wrap_log2 = 30

  ! the modulus of the contacts' fingerprint in ctr(c_contact_hash) (pyflow_friction
  ! contact_set_hash): 2^31 - 1, a prime
  integer(int64), parameter, public :: hash_mod = 2147483647_int64

  ! mon(:): the run-time monitor tolerances (<= 0 switches one off)
  integer, parameter, public :: o_wall_tol = 1, o_obstacle_tol = 2, o_energy_jump = 3, &
    nmon = 3

  ! prm(:) (real64): the model's real parameters, as the entry points take them: the
  ! box lx, ly; the walls' width w; the obstacle's diameter sigma_obs (its force's);
  ! the stiffness K of walls and obstacle (kw); the pair law's alpha and eps; the
  ! drive f_ext; the drag zeta; the step dt; the list's nominal skin; the friction b
  ! (0: none) and its solve's relative tolerance cg_tol
  integer, parameter, public :: p_lx = 1, p_ly = 2, p_w = 3, p_sigma_obs = 4, p_kw = 5, &
    p_alpha = 6, p_eps = 7, p_f_ext = 8, p_zeta = 9, p_dt = 10, p_skin = 11, p_b = 12, &
    p_cg_tol = 13, nprm = 13

  ! sw(:) (int32): the scene's switches and the method: the pair law (mode: 1 Hertz,
  ! 2 harmonic, 0 general alpha); walls and obstacle (0 leaves that term out); pery
  ! (periodic in y: the bulk box); pairy (pairs interact through the y boundary
  ! although walls confine); split (walls and obstacle as a sub-step after the pair
  ! step); method (1 Euler, 2 Heun); cg_maxit (the friction solve's iteration bound)
  integer, parameter, public :: w_mode = 1, w_walls = 2, w_obstacle = 3, w_pery = 4, &
    w_pairy = 5, w_split = 6, w_method = 7, w_cg_maxit = 8, nsw = 8

end module pyflow_layout
