! Forces of the paper's model (Eq. overdamped_dynamics, right-hand side):
!   f_i = f_i^int + f_i^wall + f_i^obs + (f_ext, 0)
! with
!   pair      v(r) = (eps/alpha) (1 - r/s_ij)^alpha   for r < s_ij     (Eq. potential)
!   walls     V = (K/2) (y - w)^2 below y = w, (K/2) (y - (ly - w))^2 above ly - w
!   obstacle  V = (K/2) (r - sigma_obs/2)^2 for r < sigma_obs/2, centre (lx/2, ly/2)
!
! The wall term is applied for every y < w (not only 0 <= y <= w as the paper's
! case split reads): a particle pushed past y = 0 is still pushed back instead of
! escaping; docs/model.md discusses it.  No state is kept between calls.
module pyflow_forces
  use, intrinsic :: iso_fortran_env, only: real64, int32
  use pyflow_layout, only: st_ok, st_coincident, st_obstacle_centre, st_layout, nmeas, &
    m_e_pair, m_e_wall, m_e_obs, m_drag_x, m_drag_y, m_sum_fx, m_sum_fy, m_f_max, &
    m_w_xx, m_w_xy, m_w_yy, m_contacts, nprm, p_lx, p_ly, p_w, p_sigma_obs, p_kw, &
    p_alpha, p_eps, p_f_ext, p_zeta, p_dt, nsw, w_mode, w_walls, w_obstacle, w_pery, &
    w_split
  use pyflow_cells, only: y_images
  implicit none
  private
  public :: compute_forces, sample_state, boundary_substep, pair_block, scatter_block, nblk
  ! the pairs by blocks of nblk: a block's pair forces wk (4 KB) stay in L1 between
  ! the two passes, where a work array over the whole list was written and read back
  ! (2.8 MB at N = 57,600: callgrind's model of a 2 MB L2 counts half the misses); 256
  ! took fewer instructions than 64 (the vector loops' set-up per block)
  integer, parameter :: nblk = 256
  ! rho = 0 only for coincident particles
  real(real64), parameter :: tiny_rho = 1.0e-150_real64
  ! meas(nmeas) (slots m_* of pyflow_layout), filled only when measure /= 0: the
  ! energies e_pair, e_wall, e_obs; the drag (force on the obstacle); sum f; max |f_i|;
  ! the pair virial W_xx, W_xy, W_yy; the number of contacts (pairs r < s_ij)

contains

  ! Total forces f (and, with measure /= 0, the measurements meas).
  ! prm, sw: the model (slots p_* and w_* of pyflow_layout), unpacked on entry into
  ! the scalars the loops use.  mode: 1 Hertz (alpha = 5/2), 2 harmonic (alpha = 2),
  ! 0 general alpha > 1.  walls, obstacle: 0 leaves that term out (a scene without it,
  ! or the pair step under the sub-step).  pery /= 0: periodic in y as well (the bulk
  ! box; shy holds the pairs' y offsets).  ysh = 0: the list has no y offsets (built
  ! without y images: every shy is zero); the Hertz and harmonic pairs then go two
  ! by two (one division for both) and shy is not read (1.4 MB a step fewer at N =
  ! 57,600), so ysh must be the list's (pyflow_cells y_images) in every caller, for
  ! the same bits.
  ! fw(2, 0:n): the forces, summed with their two components side by side (column
  ! 0 unused: with it, the scatter's address of disk i is 16 i, one instruction
  ! fewer an access); tof /= 0 copies them into f(n, 2) at the end (needed with
  ! measure /= 0), else f is not touched (run_steps' plain Euler step reads fw).
  ! init = 0: fw holds (f_ext, 0) already on entry (run_steps' Euler move leaves it
  ! so: one pass over the forces fewer, 4% of their time at N = 57,600); 1: set here.
  ! nb, bnd: the disks the wall and obstacle terms visit (pyflow_cells boundary_list:
  ! bnd(1:nb(1), 1) and bnd(1:nb(2), 2), built with the list); nb(k) < 0 visits every
  ! disk (sample_state: a state off the step loop's list).
  ! flags /= 0 (the friction solve's contacts, pyflow_integrate): flag(k) whether pair
  ! k of the list is in contact (u = 1 - rho > 0, i.e. rho < 1, contact_graph's rule:
  ! the one definition of a contact in a step, which the friction's rows are built
  ! from), nchg the number of pairs
  ! where it differs from was(k) (the flags of the call before on the same list) and
  ! kc(1:nchg) those pairs in the list's order; with flags = 0, was, flag and kc are
  ! not touched (size 1 will do) and nchg = 0.
  ! status (pyflow_layout): 0 ok; 4 two particles at the same point (measure only; bad
  ! = the first); 5 a particle exactly at the obstacle centre (bad = particle).
  ! (Over 60 lines on purpose: one branch-free pair loop per force law, the choice of
  ! law outside the loops, so that each loop vectorises.)
  subroutine compute_forces(n, x, npmax, npairs, pi, pj, shx, shy, ivs, prm, sw, ysh, &
                            measure, fw, f, tof, meas, status, bad, flags, was, flag, kc, &
                            nchg, init, nb, bnd)
    integer, intent(in) :: n, npmax, npairs, sw(nsw), ysh, measure
    integer, intent(in) :: flags, init, tof
    integer, intent(in) :: nb(2), bnd(:, :)
    real(real64), intent(in) :: x(n, 2), shx(npmax), shy(npmax), ivs(npmax)
    integer, intent(in) :: pi(npmax), pj(npmax)
    real(real64), intent(in) :: prm(nprm)
    real(real64), intent(inout) :: fw(2, 0:n), f(n, 2)
    real(real64), intent(out) :: meas(nmeas)
    integer, intent(out) :: status, bad
    logical(1), intent(in) :: was(*)
    logical(1), intent(inout) :: flag(*)
    integer, intent(inout) :: kc(*)
    integer, intent(out) :: nchg
    real(real64) :: wk(2, nblk), uk(nblk)
    logical(1) :: c
    integer :: i, j, k, k0, m, nv
    real(real64) :: fx, fy, am1, fm2
    real(real64) :: e_wall, e_obs, dragx, dragy, ytop, rad, gap, yi, pm(5)
    real(real64) :: lx, ly, w, sigma_obs, kw, alpha, eps, f_ext
    integer :: hit, mode, walls, obstacle, pery

    lx = prm(p_lx)
    ly = prm(p_ly)
    w = prm(p_w)
    sigma_obs = prm(p_sigma_obs)
    kw = prm(p_kw)
    alpha = prm(p_alpha)
    eps = prm(p_eps)
    f_ext = prm(p_f_ext)
    mode = sw(w_mode)
    walls = sw(w_walls)
    obstacle = sw(w_obstacle)
    pery = sw(w_pery)
    status = st_ok
    bad = 0
    meas = 0.0_real64
    e_wall = 0.0_real64; e_obs = 0.0_real64; dragx = 0.0_real64; dragy = 0.0_real64
    pm = 0.0_real64
    am1 = alpha - 1.0_real64

    if (init /= 0) then
      do i = 1, n
        fw(1, i) = f_ext
        fw(2, i) = 0.0_real64
      end do
    end if

    ! walls and obstacle: only the disks of their lists (a test per disk over all of
    ! them was 1/5 of a step's instructions at N = 900); each disk's force as before
    if (walls /= 0) then
      ytop = ly - w
      nv = merge(n, nb(1), nb(1) < 0)
      do m = 1, nv
        i = m
        if (nb(1) >= 0) i = bnd(m, 1)
        yi = x(i, 2)
        if (yi < w) then
          fw(2, i) = fw(2, i) + kw * (w - yi)
          if (measure /= 0) e_wall = e_wall + 0.5_real64 * kw * (w - yi)**2
        else if (yi > ytop) then
          fw(2, i) = fw(2, i) - kw * (yi - ytop)
          if (measure /= 0) e_wall = e_wall + 0.5_real64 * kw * (yi - ytop)**2
        end if
      end do
    end if

    if (obstacle /= 0) then
      rad = 0.5_real64 * sigma_obs
      nv = merge(n, nb(2), nb(2) < 0)
      do m = 1, nv
        i = m
        if (nb(2) >= 0) i = bnd(m, 2)
        call obstacle_force(x(i, 1), x(i, 2), lx, ly, rad, kw, pery, hit, fx, fy, gap)
        if (hit == 0) cycle
        if (hit == 2) then                 ! at the centre the direction is undefined
          status = st_obstacle_centre
          bad = i
        end if
        fw(1, i) = fw(1, i) + fx
        fw(2, i) = fw(2, i) + fy
        if (measure /= 0) then
          e_obs = e_obs + 0.5_real64 * kw * gap * gap
          dragx = dragx - fx                ! force of the particles on the obstacle
          dragy = dragy - fy
        end if
      end do
    end if

    ! Pair forces, block by block in two passes: a branch-free pass over the block
    ! that the compiler vectorises, then the scatter.  With rho = r/s_ij and
    ! u = max(0, 1-rho),
    ! f_ij = (eps/s) u^(alpha-1) r_ij/r = eps (1/s)^2 u^(alpha-1) / rho * r_ij,
    ! which is exactly zero for pairs out of contact.  Each disk's sum runs over the
    ! pairs in the list's order, as in one pass over the whole list.
    nchg = 0
    do k0 = 1, npairs, nblk
      m = min(npairs, k0 + nblk - 1)
      call pair_block(n, x, npmax, k0, m, pi, pj, shx, shy, ivs, eps, am1, mode, ysh, wk, &
                      uk)
      call scatter_block(n, npmax, k0, m, pi, pj, wk, fw)
      if (flags /= 0) then
        ! the contact flags from u (a contact is u > 0, i.e. rho < 1: contact_graph's
        ! rule), in a loop of their own that the compiler vectorises, and the changed
        ! pairs collected (at kc(nchg + 1), kept by advancing nchg: branch-free) only
        ! in a block where some changed, most blocks of most steps none (the flags in
        ! the scatter's loop, with its collection for every pair, cost 3 us a step at
        ! N = 900, docs/benchmarks_step.md)
        nv = 0
        do k = k0, m
          c = uk(k - k0 + 1) > 0.0_real64
          nv = nv + merge(1, 0, c .neqv. was(k))
          flag(k) = c
        end do
        if (nv /= 0) then
          do k = k0, m
            kc(nchg + 1) = k
            nchg = nchg + merge(1, 0, flag(k) .neqv. was(k))
          end do
        end if
      end if
      if (measure /= 0) call pair_measure(n, x, npmax, k0, m, pi, pj, shx, shy, alpha, &
                                          mode, wk, uk, pm, status, bad)
    end do

    if (tof /= 0) then
      do i = 1, n
        f(i, 1) = fw(1, i)
        f(i, 2) = fw(2, i)
      end do
    end if

    if (measure /= 0) then                   ! (with tof /= 0)
      fm2 = 0.0_real64
      do i = 1, n
        fm2 = max(fm2, f(i, 1)**2 + f(i, 2)**2)
      end do
      meas(m_e_pair) = eps / alpha * pm(1)
      meas(m_w_xx) = pm(2)
      meas(m_w_xy) = pm(3)
      meas(m_w_yy) = pm(4)
      meas(m_contacts) = pm(5)
      meas(m_e_wall) = e_wall
      meas(m_e_obs) = e_obs
      meas(m_drag_x) = dragx
      meas(m_drag_y) = dragy
      meas(m_sum_fx) = sum(f(:, 1))
      meas(m_sum_fy) = sum(f(:, 2))
      meas(m_f_max) = sqrt(fm2)
    end if
  end subroutine compute_forces

  ! The pair forces of the list's pairs k0..m (a block, m - k0 < nblk) into
  ! wk(:, k - k0 + 1): f_ij = eps (1/s)^2 u^(alpha-1) / rho * r_ij with rho = r/s_ij and
  ! u = max(0, 1-rho) (Eq. potential's force), exactly zero out of contact, and u into
  ! uk(k - k0 + 1) (for pair_measure: a contact is u > 0); mode, ysh as compute_forces.  Branch-free loops, the choice of law outside them, so that each
  ! vectorises.
  subroutine pair_block(n, x, npmax, k0, m, pi, pj, shx, shy, ivs, eps, am1, mode, ysh, &
                        wk, uk)
    integer, intent(in) :: n, npmax, k0, m, mode, ysh
    real(real64), intent(in) :: x(n, 2), shx(npmax), shy(npmax), ivs(npmax), eps, am1
    integer, intent(in) :: pi(npmax), pj(npmax)
    real(real64), intent(out) :: wk(2, nblk), uk(nblk)
    integer :: i, j, k, h, kb, kt
    real(real64) :: dx, dy, u, fr, is2, rho, dxb, dyb, ub, is2b, rhob, rab, frb
    ! The divider bounds these loops (square roots and a division a pair).  In the
    ! walled channel (no y offsets) the block's two halves go side by side: pair k
    ! and pair k + h share one division, 1/(rho_a rho_b), whose products with
    ! rho_b and rho_a are 1/rho_a and 1/rho_b to within 2 ulp (rho >= tiny_rho:
    ! no underflow).  The one-pair loops after them do the rest (an odd block's
    ! last pair; every pair with y offsets or a general alpha), adding shy always (a
    ! zero without y images: with the test in the loop gfortran vectorised it only
    ! while the body stayed small enough to unswitch).
    kt = k0
    if (ysh == 0 .and. mode /= 0) then
      h = (m - k0 + 1) / 2
      kt = k0 + 2 * h
      if (mode == 1) then                  ! Hertz (two loops: each vectorises)
        do k = k0, k0 + h - 1
          kb = k + h
          i = pi(k)
          j = pj(k)
          dx = x(i, 1) - x(j, 1) + shx(k)
          dy = x(i, 2) - x(j, 2)
          is2 = ivs(k) * ivs(k)
          rho = max(tiny_rho, sqrt((dx * dx + dy * dy) * is2))
          u = max(0.0_real64, 1.0_real64 - rho)
          i = pi(kb)
          j = pj(kb)
          dxb = x(i, 1) - x(j, 1) + shx(kb)
          dyb = x(i, 2) - x(j, 2)
          is2b = ivs(kb) * ivs(kb)
          rhob = max(tiny_rho, sqrt((dxb * dxb + dyb * dyb) * is2b))
          ub = max(0.0_real64, 1.0_real64 - rhob)
          rab = 1.0_real64 / (rho * rhob)
          fr = eps * is2 * u * sqrt(u) * (rhob * rab)
          frb = eps * is2b * ub * sqrt(ub) * (rho * rab)
          wk(1, k - k0 + 1) = fr * dx
          wk(2, k - k0 + 1) = fr * dy
          wk(1, kb - k0 + 1) = frb * dxb
          wk(2, kb - k0 + 1) = frb * dyb
          uk(k - k0 + 1) = u
          uk(kb - k0 + 1) = ub
        end do
      else                                 ! harmonic
        do k = k0, k0 + h - 1
          kb = k + h
          i = pi(k)
          j = pj(k)
          dx = x(i, 1) - x(j, 1) + shx(k)
          dy = x(i, 2) - x(j, 2)
          is2 = ivs(k) * ivs(k)
          rho = max(tiny_rho, sqrt((dx * dx + dy * dy) * is2))
          u = max(0.0_real64, 1.0_real64 - rho)
          i = pi(kb)
          j = pj(kb)
          dxb = x(i, 1) - x(j, 1) + shx(kb)
          dyb = x(i, 2) - x(j, 2)
          is2b = ivs(kb) * ivs(kb)
          rhob = max(tiny_rho, sqrt((dxb * dxb + dyb * dyb) * is2b))
          ub = max(0.0_real64, 1.0_real64 - rhob)
          rab = 1.0_real64 / (rho * rhob)
          fr = eps * is2 * u * (rhob * rab)
          frb = eps * is2b * ub * (rho * rab)
          wk(1, k - k0 + 1) = fr * dx
          wk(2, k - k0 + 1) = fr * dy
          wk(1, kb - k0 + 1) = frb * dxb
          wk(2, kb - k0 + 1) = frb * dyb
          uk(k - k0 + 1) = u
          uk(kb - k0 + 1) = ub
        end do
      end if
    end if
    select case (mode)
    case (1)                               ! Hertz: u^(3/2) = u sqrt(u), no pow
      do k = kt, m
        i = pi(k)
        j = pj(k)
        dx = x(i, 1) - x(j, 1) + shx(k)
        dy = x(i, 2) - x(j, 2) + shy(k)
        is2 = ivs(k) * ivs(k)
        rho = sqrt((dx * dx + dy * dy) * is2)
        u = max(0.0_real64, 1.0_real64 - rho)
        fr = eps * is2 * u * sqrt(u) / max(rho, tiny_rho)
        wk(1, k - k0 + 1) = fr * dx
        wk(2, k - k0 + 1) = fr * dy
        uk(k - k0 + 1) = u
      end do
    case (2)                               ! harmonic: u^1
      do k = kt, m
        i = pi(k)
        j = pj(k)
        dx = x(i, 1) - x(j, 1) + shx(k)
        dy = x(i, 2) - x(j, 2) + shy(k)
        is2 = ivs(k) * ivs(k)
        rho = sqrt((dx * dx + dy * dy) * is2)
        u = max(0.0_real64, 1.0_real64 - rho)
        fr = eps * is2 * u / max(rho, tiny_rho)
        wk(1, k - k0 + 1) = fr * dx
        wk(2, k - k0 + 1) = fr * dy
        uk(k - k0 + 1) = u
      end do
    case default                           ! general alpha > 1
      do k = k0, m
        i = pi(k)
        j = pj(k)
        dx = x(i, 1) - x(j, 1) + shx(k)
        dy = x(i, 2) - x(j, 2) + shy(k)
        is2 = ivs(k) * ivs(k)
        rho = sqrt((dx * dx + dy * dy) * is2)
        u = max(0.0_real64, 1.0_real64 - rho)
        fr = eps * is2 * u**am1 / max(rho, tiny_rho)
        wk(1, k - k0 + 1) = fr * dx
        wk(2, k - k0 + 1) = fr * dy
        uk(k - k0 + 1) = u
      end do
    end select
  end subroutine pair_block

  ! Add the block's pair forces wk to fw (+ on i, - on j), in the list's order: two
  ! 16-byte read-modify-writes per pair, fw's components side by side (four 8-byte
  ! ones into f(n, 2) before: 2.6 against 3.7 us at N = 900 in a loop of its own; one
  ! line per disk at large N); summing the i part in registers measured 7% faster at
  ! N = 900 but 25% slower at N = 57600 (docs/benchmarks.md)
  pure subroutine scatter_block(n, npmax, k0, m, pi, pj, wk, fw)
    integer, intent(in) :: n, npmax, k0, m, pi(npmax), pj(npmax)
    real(real64), intent(in) :: wk(2, nblk)
    real(real64), intent(inout) :: fw(2, 0:n)
    integer :: i, j, k
    real(real64) :: a1, a2, w1, w2
    do k = k0, m
      i = pi(k)
      j = pj(k)
      w1 = wk(1, k - k0 + 1)
      w2 = wk(2, k - k0 + 1)
      a1 = fw(1, i) + w1                 ! (loads before stores: one vector each)
      a2 = fw(2, i) + w2
      fw(1, i) = a1
      fw(2, i) = a2
      a1 = fw(1, j) - w1
      a2 = fw(2, j) - w2
      fw(1, j) = a1
      fw(2, j) = a2
    end do
  end subroutine scatter_block

  ! Pair energy, virial and contact count of the pairs k0..k1 from their pair forces
  ! wk(:, k - k0 + 1) and u = 1 - r/s_ij uk(k - k0 + 1) (pair_block's: the contacts
  ! and the overlaps the forces had), added to pm (sum of u^alpha, W_xx, W_xy, W_yy,
  ! contacts) in the list's order; e_pair = (eps/alpha) pm(1) (compute_forces).  No
  ! division and at most one square root a pair (this pass had the distance's root, a
  ! division by alpha a pair and its own test of a contact, r^2 / s^2 < 1).
  subroutine pair_measure(n, x, npmax, k0, k1, pi, pj, shx, shy, alpha, mode, wk, uk, &
                          pm, status, bad)
    integer, intent(in) :: n, npmax, k0, k1, mode
    real(real64), intent(in) :: x(n, 2), shx(npmax), shy(npmax), alpha
    real(real64), intent(in) :: wk(:, :), uk(:)
    integer, intent(in) :: pi(npmax), pj(npmax)
    real(real64), intent(inout) :: pm(5)
    integer, intent(inout) :: status, bad
    integer :: i, j, k
    real(real64) :: dx, dy, r2, u, e, wxx, wxy, wyy, nc
    e = pm(1); wxx = pm(2); wxy = pm(3); wyy = pm(4); nc = pm(5)
    do k = k0, k1
      u = uk(k - k0 + 1)
      if (.not. (u > 0.0_real64)) cycle
      i = pi(k)
      j = pj(k)
      dx = x(i, 1) - x(j, 1) + shx(k)
      dy = x(i, 2) - x(j, 2) + shy(k)
      r2 = dx * dx + dy * dy
      if (r2 == 0.0_real64 .and. status == st_ok) then
        status = st_coincident
        bad = i
      end if
      select case (mode)
      case (1)
        e = e + u * u * sqrt(u)
      case (2)
        e = e + u * u
      case default
        e = e + u**alpha
      end select
      wxx = wxx + dx * wk(1, k - k0 + 1)
      wxy = wxy + dx * wk(2, k - k0 + 1)
      wyy = wyy + dy * wk(2, k - k0 + 1)
      nc = nc + 1.0_real64
    end do
    pm = [e, wxx, wxy, wyy, nc]
  end subroutine pair_measure

  ! Forces and measurements of one state: Simulation.forces/energy/... and the step
  ! loop's sampler (which passes its own scratch work(2, n); from Python the f2py
  ! wrapper allocates it).
  ! sw(w_split) /= 0 (the seed-code scene, see boundary_substep): energies, virial and
  ! contacts are those of the state x; f returns the effective force of the next
  ! step, zeta (r(t+dt) - r(t)) / dt, and drag and sum f (and max |f_i|) are taken
  ! from it, so the obstacle drag is the constraint force the sub-step applies (the
  ! soft obstacle force at a projected state is ~0 and would read as no drag).
  ! meas(:) must have nmeas slots, prm and sw theirs (status 12 otherwise: nothing is
  ! computed).
  subroutine sample_state(n, x, npmax, npairs, pi, pj, shx, shy, ivs, prm, sw, work, f, &
                          meas, status, bad)
    integer, intent(in) :: n, npmax, npairs
    real(real64), intent(in) :: x(n, 2), shx(npmax), shy(npmax), ivs(npmax)
    integer(int32), intent(in) :: pi(npmax), pj(npmax)
    real(real64), intent(in) :: prm(:)
    integer(int32), intent(in) :: sw(:)
    real(real64), intent(inout) :: work(2, 0:n)
    real(real64), intent(out) :: f(n, 2)
    real(real64), intent(inout) :: meas(:)
    integer, intent(out) :: status, bad
!f2py integer intent(hide), depend(x) :: n = shape(x, 0)
!f2py integer intent(hide), depend(pi) :: npmax = len(pi)
!f2py intent(hide) :: work
    real(real64), allocatable :: xt(:, :)
    real(real64) :: scratch(nmeas), cf(3), fm2, dtz
    integer :: i, nok(1), nchg, noi(1, 2), pair(nsw), ysh
    integer, parameter :: all(2) = [-1, -1]   ! walls and obstacle over every disk
    logical(1) :: nowas(1), nofl(1)      ! (no contact flags here)
    if (size(meas) /= nmeas .or. size(prm) /= nprm .or. size(sw) /= nsw) then
      status = st_layout
      bad = 0
      return
    end if
    ! ysh as the step loop sets it: the same pair loops, so a sample's forces are the
    ! step's bit for bit (the step after a sample moves from them)
    ysh = y_images(sw)
    call compute_forces(n, x, npmax, npairs, pi, pj, shx, shy, ivs, prm, sw, ysh, 1, work, &
                        f, 1, meas, status, bad, 0, nowas, nofl, nok, nchg, 1, all, noi)
    if (sw(w_split) == 0 .or. status /= 0) return
    pair = sw                             ! the pair step's forces: no walls, no obstacle
    pair(w_walls) = 0
    pair(w_obstacle) = 0
    call compute_forces(n, x, npmax, npairs, pi, pj, shx, shy, ivs, prm, pair, ysh, 0, &
                        work, &
                        f, 1, scratch, status, bad, 0, nowas, nofl, nok, nchg, 1, all, noi)
    if (status /= 0) return
    dtz = prm(p_dt) / prm(p_zeta)
    allocate (xt(n, 2))
    xt = x + dtz * f
    call boundary_substep(n, xt, prm, sw, cf, status, bad)
    if (status /= 0) return
    f = (xt - x) / dtz
    meas(m_drag_x) = -cf(1)
    meas(m_drag_y) = -cf(2)
    meas(m_sum_fx) = sum(f(:, 1))
    meas(m_sum_fy) = sum(f(:, 2))
    fm2 = 0.0_real64
    do i = 1, n
      fm2 = max(fm2, f(i, 1)**2 + f(i, 2)**2)
    end do
    meas(m_f_max) = sqrt(fm2)
  end subroutine sample_state

  ! The seed authors' boundary scheme (the "seed_code" scene, not the paper's model;
  ! docs/model.md): after the pair step, each particle's wall force is evaluated at
  ! its moved position and applied as an Euler sub-step, then the obstacle force at
  ! the position after that,
  !   y <- y + (dt/zeta) K (w - y)   for y < w   (likewise below the top wall),
  !   r <- r - (dt/zeta) K (|r - c| - sigma_obs/2) (r - c)/|r - c|   inside the obstacle,
  ! so that with K dt / zeta = 1 both are projections onto the surfaces (hard
  ! constraints).  cf(1:2) returns the summed obstacle force on the particles, cf(3)
  ! the summed wall force (y).  status 5: a particle exactly at the obstacle centre.
  subroutine boundary_substep(n, x, prm, sw, cf, status, bad)
    integer, intent(in) :: n, sw(nsw)
    real(real64), intent(inout) :: x(n, 2)
    real(real64), intent(in) :: prm(nprm)
    real(real64), intent(out) :: cf(3)
    integer, intent(out) :: status, bad
    integer :: i, hit, walls, obstacle
    real(real64) :: ytop, rad, fx, fy, gap, lx, ly, w, sigma_obs, kw, dtz
    lx = prm(p_lx)
    ly = prm(p_ly)
    w = prm(p_w)
    sigma_obs = prm(p_sigma_obs)
    kw = prm(p_kw)
    dtz = prm(p_dt) / prm(p_zeta)
    walls = sw(w_walls)
    obstacle = sw(w_obstacle)
    status = st_ok
    bad = 0
    cf = 0.0_real64
    ytop = ly - w
    rad = 0.5_real64 * sigma_obs
    do i = 1, n
      if (walls /= 0) then
        if (x(i, 2) < w) then
          fy = kw * (w - x(i, 2))
        else if (x(i, 2) > ytop) then
          fy = -kw * (x(i, 2) - ytop)
        else
          fy = 0.0_real64
        end if
        x(i, 2) = x(i, 2) + dtz * fy
        cf(3) = cf(3) + fy
      end if
      if (obstacle /= 0) then
        call obstacle_force(x(i, 1), x(i, 2), lx, ly, rad, kw, 0, hit, fx, fy, gap)
        if (hit == 2) then
          status = st_obstacle_centre
          bad = i
          return
        end if
        if (hit == 1) then
          x(i, 1) = x(i, 1) + dtz * fx
          x(i, 2) = x(i, 2) + dtz * fy
          cf(1) = cf(1) + fx
          cf(2) = cf(2) + fy
        end if
      end if
    end do
  end subroutine boundary_substep

  ! The harmonic obstacle force on a centre at (px, py) (Eq. for f_i^obs): centre
  ! (lx/2, ly/2), radius rad, nearest image in x (positions are only locally
  ! unwrapped) and in y when pery /= 0.  hit: 0 outside, 1 inside, 2 exactly at the
  ! centre (direction undefined: fx = fy = 0).  gap = r - rad (< 0 inside).
  pure subroutine obstacle_force(px, py, lx, ly, rad, kw, pery, hit, fx, fy, gap)
    real(real64), intent(in) :: px, py, lx, ly, rad, kw
    integer, intent(in) :: pery
    integer, intent(out) :: hit
    real(real64), intent(out) :: fx, fy, gap
    real(real64) :: cx, cy, dx, dy, r2, r
    hit = 0
    fx = 0.0_real64
    fy = 0.0_real64
    gap = 0.0_real64
    cx = 0.5_real64 * lx
    cy = 0.5_real64 * ly
    dy = py - cy
    if (pery /= 0) then
      if (dy > cy) then
        dy = dy - ly
      else if (dy < -cy) then
        dy = dy + ly
      end if
    end if
    if (abs(dy) >= rad) return
    dx = px - cx
    if (dx > cx) then
      dx = dx - lx
    else if (dx < -cx) then
      dx = dx + lx
    end if
    r2 = dx * dx + dy * dy
    if (r2 >= rad * rad) return
    r = sqrt(r2)
    gap = r - rad
    if (r > 0.0_real64) then
      hit = 1
      fx = -kw * gap * dx / r
      fy = -kw * gap * dy / r
    else
      hit = 2
    end if
  end subroutine obstacle_force

end module pyflow_forces
