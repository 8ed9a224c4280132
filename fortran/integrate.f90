! Integration of the overdamped dynamics (paper, Eq. overdamped_dynamics) by explicit
! Euler, the paper's method,
!   r_i(t + dt) = r_i(t) + (dt / zeta) f_i(t),
! or by Heun's second-order method (for the accuracy study), many steps per call, with
! the Verlet list rebuilt inside the loop whenever the largest displacement since the
! last build exceeds skin/2, and the requested measurements taken every sample_every
! steps.
!
! All state lives in the caller's arrays (nothing is kept between calls):
!   x(n,2)     positions, x only locally unwrapped (wrapped into [0, lx) at each build)
!   img(n,2)   periods crossed: the unwrapped x is x + img(:,1) lx (y: img(:,2) ly,
!              in the y-periodic bulk box only)
!   xref(n,2)  positions at the last build (the list is a function of xref alone)
!   xs(n,2)    unwrapped positions at the last sample
!   lab(n)     each storage slot's disk label (1-based): the storage may be re-sorted
!              between calls (pyflow.engine.order); only the contacts' fingerprint
!              reads it
!   ctr, est   the packed counters and estimates (slots c_* and e_* of pyflow_layout)
!   prm, sw    the model's parameters and switches (slots p_* and w_*; read only),
!              unpacked into scalars on entry
!   v(n,2,3)   the friction solve's history levels (b > 0 only; ctr(c_vhist) of them
!              valid): the velocities of the last three steps, the older ones moved
!              where the contacts changed (pyflow_friction level_shift); the next
!              solve starts from their extrapolation (pyflow_friction extrapolate);
!              held during a call in the solve's own order (run_steps' hs) and
!              written back at its end
! The trajectory does not depend on how the steps are split into calls nor on the
! sampling: a sample's forces are the step's own bit for bit (the plain Euler step
! after a sample moves from them), and the measurements never feed the update.
!
! Bubble-bubble friction (b > 0, the paper's perspective): each step solves
! (zeta I + b L) v = f at the step's positions (pyflow_friction) and moves
! r(t + dt) = r(t) + dt v; Heun solves again at the predictor.  b = 0 skips the solve:
! the update is the frictionless one, bit for bit.
module pyflow_integrate
  use, intrinsic :: iso_fortran_env, only: real64, int64, int32
  use pyflow_layout
  use pyflow_cells, only: wrap_x, build_list, boundary_list, skin_in_force, y_images, &
                         list_reach
  use pyflow_forces, only: compute_forces, sample_state, boundary_substep, pair_block, &
                          scatter_block, nblk
  use pyflow_friction, only: contacts_from_flags, rows_setup, rows_update, solve_rows, &
                             sweep_order, extrapolate_levels, level_shift, &
                             contact_set_hash, contact_hash_update, wl
  implicit none
  private
  public :: run_steps

contains

  ! status (st_* of pyflow_layout): 0 done; 1 list capacity too small (npairs = size
  ! needed; the state is consistent, grow the list and call again for the remaining
  ! steps); 2 non-finite position (bad = particle); 3 box too short for the list
  ! cutoff; 4 coincident particles; 5 particle at the obstacle centre; 6 sample
  ! capacity (columns of samples) too small; 8 a particle beyond a wall's outer face by
  ! more than mon(o_wall_tol); 9 a particle deeper than mon(o_obstacle_tol) inside the
  ! obstacle; 10 the energy rose by more than mon(o_energy_jump) per particle between
  ! two samples.  For 8-10 bad = particle (0 for 10), and the sampled state is the
  ! state at the step ctr(c_step).  11: split /= 0 with method /= 1 (refused).
  ! 12: a packed array (prm, sw, ctr, est, mon, samples' rows) of the wrong size
  ! (nothing done).  13: a coordinate 2^wrap_log2 periods or more from the box (bad =
  ! particle).
  ! 14: the friction solve did not reach cg_tol in cg_maxit iterations (the step is
  ! not taken; the state is that of step ctr(c_step)).  15: b > 0 with split /= 0
  ! (refused, nothing done: the sub-step scheme has no friction solve).
  ! sw(w_method): 1 explicit Euler, 2 Heun (explicit trapezoid, second order):
  !   r* = r + dt f(r)/zeta,  r(t+dt) = r + dt (f(r) + f(r*)) / (2 zeta).
  ! est(e_skin) > 0 is the skin in force; est(e_pending) /= 0 survives a list-growth
  ! retry; all kept by the caller.
  ! (In the transient from a Poisson start one predictor step can move a disk farther
  ! than skin/2; the list is then rebuilt with a skin 2.5 times that move, and the next
  ! ordinary rebuild returns to the nominal skin.)
  ! sw(w_pairy) /= 0: pairs interact through the y boundary (minimum image in y)
  ! although walls confine (the seed-code scene); sw(w_split) /= 0: walls and obstacle
  ! act as a sub-step after the pair step (pyflow_forces boundary_substep; Euler only).
  ! b = prm(p_b) > 0: friction, solved to prm(p_cg_tol) in sw(w_cg_maxit) iterations.
  ! steps_done counts the steps taken in this call.
  ! (Over 60 lines: the declarations and argument checks; the step loop itself is ~50
  ! lines, with the rebuild, the sample and the Heun average as internal procedures.)
  subroutine run_steps(n, x, img, xref, xs, d, lab, prm, sw, v, mon, est, maxpairs, pi, &
                       pj, shx, shy, ivs, nb, bnd, ctr, nsteps, sample_every, f, samples, &
                       nsampled, steps_done, npairs, status, bad)
    integer, intent(in) :: n, maxpairs
    ! the label of each storage slot (1-based; pyflow.engine.order): the contacts'
    ! fingerprint hashes labels, so that a re-sort of the storage changes none
    integer(int32), intent(in) :: lab(n)
    real(real64), intent(inout) :: v(n, 2, 3)
    real(real64), intent(inout) :: x(n, 2), xref(n, 2), xs(n, 2)
    integer(int32), intent(inout) :: img(n, 2)
    real(real64), intent(in) :: d(n)
    real(real64), intent(in) :: prm(:)
    integer(int32), intent(in) :: sw(:)
    real(real64), intent(in) :: mon(:)
    real(real64), intent(inout) :: est(:)
    integer(int32), intent(inout) :: pi(maxpairs), pj(maxpairs)
    real(real64), intent(inout) :: shx(maxpairs), shy(maxpairs), ivs(maxpairs)
    ! the disks within reach of the walls and of the obstacle (pyflow_cells
    ! boundary_list), built with the list from xref; nb(1) < 0 (a restored state, whose
    ! list the caller rebuilt from xref): built from xref here, first
    integer(int32), intent(inout) :: nb(2), bnd(n, 2)
    integer(int64), intent(inout) :: ctr(:)
    integer(int64), intent(in) :: nsteps, sample_every
    real(real64), intent(inout) :: f(n, 2)
    ! samples(nsq, nsmp): column k the k-th sample of this call (columns past
    ! nsampled are left as they were)
    real(real64), intent(inout) :: samples(:, :)
    integer, intent(out) :: nsampled, npairs, status, bad
    integer(int64), intent(out) :: steps_done
!f2py integer intent(hide), depend(x) :: n = shape(x, 0)
!f2py integer intent(hide), depend(pi) :: maxpairs = len(pi)
    real(real64) :: meas(nmeas), dtz, half2, d2, sk
    real(real64) :: cf(3)
    integer :: i, np, perl, nsmp, nchg
    ! the model's scalars the step uses (prm, sw), and the switches of the step's
    ! forces, sws: walls and obstacle off where they act as the sub-step
    real(real64) :: lx, ly, f_ext, zeta, dt, skin, b, cg_tol
    integer :: pery, split, method, cg_maxit, sws(nsw)
    logical :: fresh, enlarge, redo, fric, over, moved
    integer :: back, head               ! the list's reach (pyflow_cells list_reach)
    ! fset: fw holds (f_ext, 0), the start of the next force sum (the Euler move's
    ! doing); fsmp: fw holds the forces at x (a sample's)
    logical :: fset, fsmp
    real(real64), allocatable :: xp(:, :), fp(:, :)
    ! the forces as compute_forces sums them (components side by side); a plain
    ! Euler step (no friction, not Heun) moves from them directly, the others from
    ! their copy in f(n, 2)
    real(real64), allocatable :: fw(:, :)
    logical :: plain
    integer, allocatable :: ci(:), cj(:)
    ! the friction solve's contact rows, degrees and diagonal (pyflow_friction
    ! rows_setup), those of the list's contact flags cflag(:, cur): built afresh on
    ! the first solve on a list (list build rows_build) and when rows_update refuses,
    ! else kept up to date from the pairs kc(1:nchg) whose flags changed (rows_update),
    ! nc contacts
    integer, allocatable :: up(:, :), dn(:, :), ous(:), ou(:), ods(:), od(:), perm(:), &
                            deg(:), kc(:)
    real(real64), allocatable :: dg(:), di(:), sd(:)
    real(real64) :: dgmax
    logical(1), allocatable :: cflag(:, :)
    integer(int64) :: rows_build
    integer :: nc
    logical :: rows_ok
    ! the contacts' fingerprint (pyflow_friction contact_set_hash): cfp that of the
    ! flags cflag(:, cur), kept up to date from the pairs changed since the flags before
    ! (cflag(:, 3 - cur); the forces write cflag(:, cur) and the changed pairs
    ! kc(1:nchg), pyflow_forces compute_forces) while the list stays (flags_build),
    ! and fp_step that of the
    ! step's own solve, stored in ctr(c_contact_hash) when the step is taken; the
    ! history is shifted at a change (pyflow_friction level_shift)
    integer(int64) :: flags_build, cfp, fp_step
    integer :: cur, shift
    logical :: jump
    ! the history v in the sweeps' order (pyflow_friction sweep_order), as the solve
    ! works in it: hs(:, :, lvl(k)) the k-th newest level ((2, n + 1): the padding's
    ! zero last), and two free slots for a step's solves (spare(1) the one kept as the
    ! new level, spare(2) Heun's corrector's, and level_shift's work once the step is
    ! taken).  Taking a step rotates the slots (no copy); v is read at the start of the
    ! call and written back at its end.
    real(real64), allocatable :: hs(:, :, :)
    integer :: lvl(3), spare(2), k

    status = st_ok
    bad = 0
    nsampled = 0
    steps_done = 0
    npairs = 0
    if (size(ctr) /= nctr .or. size(est) /= nest .or. size(mon) /= nmon .or. &
        size(samples, 1) /= nsq .or. size(prm) /= nprm .or. size(sw) /= nsw) then
      status = st_layout
      return
    end if
    lx = prm(p_lx)
    ly = prm(p_ly)
    f_ext = prm(p_f_ext)
    zeta = prm(p_zeta)
    dt = prm(p_dt)
    skin = prm(p_skin)
    b = prm(p_b)
    cg_tol = prm(p_cg_tol)
    pery = sw(w_pery)
    split = sw(w_split)
    method = sw(w_method)
    cg_maxit = sw(w_cg_maxit)
    nsmp = size(samples, 2)
    np = int(ctr(c_pairs))
    npairs = np
    if (split /= 0 .and. method /= 1) then
      status = st_method
      return
    end if
    fric = b > 0.0_real64
    if (fric .and. split /= 0) then
      status = st_friction_substep
      return
    end if
    if (fric) then
      allocate (ci(maxpairs), cj(maxpairs), cflag(maxpairs, 2), kc(maxpairs), &
                up(wl, n), dn(wl, n), ous(n + 1), ods(n + 1), ou(maxpairs), &
                od(maxpairs), deg(n), dg(n), di(n), sd(n), perm(n), hs(2, n + 1, 5))
      rows_build = -1
      flags_build = -1
      cfp = 0
      fp_step = -1
      cur = 1
      cflag = .false.
      call sweep_order(n, perm)
      do k = 1, 3
        do i = 1, n
          hs(1, i, k) = v(perm(i), 1, k)
          hs(2, i, k) = v(perm(i), 2, k)
        end do
      end do
      hs(:, n + 1, :) = 0.0_real64
      lvl = [1, 2, 3]
      spare = [4, 5]
    end if
    if (.not. fric) then               ! (the forces leave them alone)
      allocate (cflag(1, 2), kc(1))
      cur = 1
    end if
    if (method == 2) allocate (xp(n, 2), fp(n, 2))
    allocate (fw(2, 0:n))
    plain = .not. fric .and. method == 1
    dtz = dt / zeta
    perl = y_images(sw)                ! the list sees the y images
    sws = sw
    if (split /= 0) then
      sws(w_walls) = 0
      sws(w_obstacle) = 0
    end if
    sk = skin_in_force(prm, est)
    half2 = (0.5_real64 * sk)**2
    fresh = .false.
    fset = .false.
    fsmp = .false.
    enlarge = est(e_pending) /= 0.0_real64

    if (ctr(c_rebuild) == 0 .and. nb(1) < 0) &
      call boundary_list(n, xref, prm, sws, est, nb, bnd)
    back = n                           ! (the list of a call before: measured here)
    head = 0
    if (ctr(c_rebuild) == 0) call list_reach(n, maxpairs, np, pi, pj, back, head)
    do
      if (ctr(c_rebuild) /= 0) then
        call rebuild()
        if (status /= st_ok) exit        ! (est(e_pending) keeps the skin to retry with)
      end if
      if (sample_every > 0) then
        if (mod(ctr(c_step), sample_every) == 0 .and. ctr(c_step) /= ctr(c_sampled)) then
          call take_sample()
          fset = .false.                   ! (fw: the sample's forces)
          ! a plain step takes the sample's forces at this x (its sum over all disks
          ! for the walls and obstacle is the lists' bit for bit)
          fsmp = plain .and. split == 0
          if (status /= st_ok) exit
        end if
      end if

      if (steps_done >= nsteps) exit

      if (fric) cur = 3 - cur
      moved = .false.
      if (plain .and. .not. fsmp) then
        call forces_and_move()
        moved = status == st_ok
      else if (.not. fsmp) then
        call compute_forces(n, x, maxpairs, np, pi, pj, shx, shy, ivs, prm, sws, perl, 0, &
                            fw, f, merge(0, 1, method == 1), meas, status, bad, merge(1, 0, fric), &
                            cflag(:, 3 - cur), cflag(:, cur), kc, nchg, merge(0, 1, fset), &
                            nb, bnd)
      end if
      fset = .false.
      fsmp = .false.
      if (status /= st_ok) exit
      if (fric .and. method == 1) then     ! (the solve reads and writes fw itself)
        call friction_solve(x, fw(:, 1:n), spare(1), .false.)
        if (status /= st_ok) exit
      else if (fric) then
        call friction_solve_nk(x, f, spare(1), .false.)
        if (status /= st_ok) exit
      end if
      if (method == 2) then
        call heun_average(redo)
        if (status /= st_ok) exit
        if (redo) cycle                    ! the predictor left the skin: rebuild first
      end if
      if (moved) then                      ! (forces_and_move did it)
      else if (method == 1) then           ! (plain, or friction's zeta v in fw)
        call euler_move_w(n, 1, n, dtz, half2, f_ext, fw, xref, x, over, bad)
      else
        call euler_move(n, dtz, half2, f_ext, f, fw, xref, x, over, bad)
      end if
      fset = .true.
      if (fric) then                       ! the step is taken
        ! the history first made consistent with a change of the contacts, at this
        ! step or at the step before (only now: a Heun step redone for its list keeps
        ! the history as it was, so its corrector starts from the unshifted one)
        jump = ctr(c_vhist) >= 1 .and. ctr(c_contact_hash) >= 0 .and. &
               fp_step /= ctr(c_contact_hash)
        shift = 0                          ! level_shift's kind
        if (jump) then
          shift = 1
        else if (ctr(c_contact_jump) == 1 .and. ctr(c_vhist) >= 2) then
          shift = 2
        end if
        if (shift /= 0) call level_shift(2 * (n + 1), shift, int(ctr(c_vhist)), &
                                         hs(:, :, lvl(1)), hs(:, :, lvl(2)), &
                                         hs(:, :, lvl(3)), hs(:, :, spare(1)), &
                                         hs(:, :, spare(2)))
        ctr(c_contact_hash) = fp_step
        ctr(c_contact_jump) = merge(1, 0, jump)
        k = lvl(3)                         ! its solve is the newest level, the
        lvl(3) = lvl(2)                    ! oldest slot is free
        lvl(2) = lvl(1)
        lvl(1) = spare(1)
        spare(1) = k
        ctr(c_vhist) = min(3_int64, ctr(c_vhist) + 1)
      end if
      if (split /= 0 .and. bad == 0) then
        call boundary_substep(n, x, prm, sw, cf, status, bad)
        if (status /= st_ok) exit
        over = .false.
        do i = 1, n
          d2 = (x(i, 1) - xref(i, 1))**2 + (x(i, 2) - xref(i, 2))**2
          if (d2 > half2) over = .true.
        end do
      end if
      ctr(c_step) = ctr(c_step) + 1
      steps_done = steps_done + 1
      fresh = .false.
      if (bad /= 0) then
        status = st_nonfinite
        exit
      end if
      if (over) ctr(c_rebuild) = 1
    end do
    if (fric) then                         ! the history back, in the disks' order
      do k = 1, 3
        do i = 1, n
          v(perm(i), 1, k) = hs(1, i, lvl(k))
          v(perm(i), 2, k) = hs(2, i, lvl(k))
        end do
      end do
    end if

  contains

    ! The plain Euler step (no friction, not Heun) with the move fused into the pair
    ! pass: after each block of pairs, the disks that no later pair touches (above
    ! head and below pi(m) - back: the list ascends in i, pyflow_cells list_reach)
    ! have their whole force, and move while their rows are in the caches; the rest
    ! move at the end.  The same sums in the same order and the same move as
    ! compute_forces then euler_move_w: the same bits (bad the highest non-finite disk
    ! as there).  Pays where the storage is in cell order (pyflow.engine.order), so
    ! that back is a few columns of disks: at N = 57,600 the move's own pass read x,
    ! fw and xref back from L3 (docs/benchmarks_step.md).
    subroutine forces_and_move()
      integer :: k0, m, i0, i1
      real(real64) :: wk(2, nblk), uk(nblk)
      ! the fewest disks a move takes (48 KB of x, fw and xref: within L2): the moves'
      ! own overheads (a call, the flag, the vector loop's ends) cost more than the
      ! caches saved when every block moved its own disks, at N = 900
      integer, parameter :: mchunk = 1024
      ! the walls and the obstacle (no pairs), and (f_ext, 0) first unless fw has it
      call compute_forces(n, x, maxpairs, 0, pi, pj, shx, shy, ivs, prm, sws, perl, 0, &
                          fw, f, 0, meas, status, bad, 0, cflag(:, 1), cflag(:, 2), kc, &
                          nchg, merge(0, 1, fset), nb, bnd)
      if (status /= st_ok) return
      over = .false.
      i0 = head + 1
      do k0 = 1, np, nblk
        m = min(np, k0 + nblk - 1)
        call pair_block(n, x, maxpairs, k0, m, pi, pj, shx, shy, ivs, prm(p_eps), &
                        prm(p_alpha) - 1.0_real64, sws(w_mode), perl, wk, uk)
        call scatter_block(n, maxpairs, k0, m, pi, pj, wk, fw)
        i1 = n
        if (m < np) i1 = pi(m) - back - 1
        if (i1 - i0 + 1 >= mchunk) then    ! (a move per block was slower at N = 900)
          call move_range(i0, i1)
          i0 = i1 + 1
        end if
      end do
      call move_range(i0, n)
      call move_range(1, head)
    end subroutine forces_and_move

    subroutine move_range(i0, i1)
      integer, intent(in) :: i0, i1
      logical :: ov
      integer :: b1
      if (i1 < i0) return
      b1 = 0
      call euler_move_w(n, i0, i1, dtz, half2, f_ext, fw, xref, x, ov, b1)
      over = over .or. ov
      bad = max(bad, b1)
    end subroutine move_range

    ! Wrap x and build the list from it (xref = x), with the skin in force.
    subroutine rebuild()
      if (.not. enlarge .and. est(e_skin) > 0.0_real64) then   ! back to the nominal skin
        est(e_skin) = 0.0_real64
        sk = skin
        half2 = (0.5_real64 * sk)**2
      end if
      call wrap_x(n, x, img, prm, sw, status, bad)
      if (status /= st_ok) return
      xref = x
      ! (the list and the boundary lists with the skin in force, sk)
      call build_list(n, xref, d, prm, sw, est, maxpairs, pi, pj, shx, shy, ivs, npairs, &
                      status, bad)
      if (status /= st_ok) return
      call boundary_list(n, xref, prm, sws, est, nb, bnd)
      enlarge = .false.
      est(e_pending) = 0.0_real64
      np = npairs
      call list_reach(n, maxpairs, np, pi, pj, back, head)
      ctr(c_pairs) = np
      ctr(c_rebuild) = 0
      ctr(c_builds) = ctr(c_builds) + 1
      fresh = .true.
    end subroutine rebuild

    ! Measure the state of step ctr(c_step) into the next column of samples, run the
    ! monitors on it, and make xs its unwrapped positions.
    subroutine take_sample()
      integer :: j
      real(real64) :: dm2, e2, vx, vy
      if (nsampled >= nsmp) then
        status = st_samples
        return
      end if
      call sample_state(n, x, maxpairs, np, pi, pj, shx, shy, ivs, prm, sw, fw, f, meas, &
                        status, bad)
      if (status /= st_ok) return
      call monitor(n, x, prm, sw, mon, meas, est, status, bad)
      if (status /= st_ok) return
      dm2 = 0.0_real64
      do j = 1, n
        vx = x(j, 1) + img(j, 1) * lx
        vy = x(j, 2) + img(j, 2) * ly
        e2 = (vx - xs(j, 1))**2 + (vy - xs(j, 2))**2
        if (e2 > dm2) dm2 = e2
        xs(j, 1) = vx
        xs(j, 2) = vy
      end do
      nsampled = nsampled + 1
      samples(s_cg_iters, nsampled) = 0.0_real64
      if (ctr(c_sampled) >= 0 .and. ctr(c_step) > ctr(c_sampled)) &
        samples(s_cg_iters, nsampled) = real(ctr(c_cg) - ctr(c_cg_mark), real64) / &
                                  real(ctr(c_step) - ctr(c_sampled), real64)
      ctr(c_cg_mark) = ctr(c_cg)
      samples(s_step, nsampled) = real(ctr(c_step), real64)
      samples(s_max_disp, nsampled) = sqrt(dm2)
      samples(s_meas:s_meas + nmeas - 1, nsampled) = meas
      ctr(c_sampled) = ctr(c_step)
    end subroutine take_sample

    ! Heun: f(r) in f becomes (f(r) + f(r*)) / 2 with the predictor r* = r + dtz f(r).
    ! The forces at r* need the list valid there: a predictor that leaves the skin
    ! asks for a rebuild instead (redo), with an enlarged skin right after a build.
    subroutine heun_average(redo)
      logical, intent(out) :: redo
      integer :: j
      real(real64) :: dm2, e2
      redo = .false.
      dm2 = 0.0_real64
      do j = 1, n
        xp(j, 1) = x(j, 1) + dtz * f(j, 1)
        xp(j, 2) = x(j, 2) + dtz * f(j, 2)
        e2 = (xp(j, 1) - xref(j, 1))**2 + (xp(j, 2) - xref(j, 2))**2
        if (e2 > dm2) dm2 = e2
        if (.not. (e2 <= huge(1.0_real64))) bad = j
      end do
      if (bad /= 0) then
        status = st_nonfinite
        return
      end if
      if (dm2 > half2) then
        if (fresh) then
          est(e_skin) = max(skin, 2.5_real64 * sqrt(dm2))
          sk = est(e_skin)
          half2 = (0.5_real64 * sk)**2
          enlarge = .true.
          est(e_pending) = 1.0_real64
        end if
        ctr(c_rebuild) = 1
        redo = .true.
        return
      end if
      if (fric) cur = 3 - cur
      call compute_forces(n, xp, maxpairs, np, pi, pj, shx, shy, ivs, prm, sws, perl, 0, &
                          fw, fp, 1, meas, status, bad, merge(1, 0, fric), &
                          cflag(:, 3 - cur), cflag(:, cur), kc, nchg, 1, nb, bnd)
      if (status /= st_ok) return
      if (fric) then
        call friction_solve_nk(xp, fp, spare(2), .true.)
        if (status /= st_ok) return
      end if
      do j = 1, n
        f(j, 1) = 0.5_real64 * (f(j, 1) + fp(j, 1))
        f(j, 2) = 0.5_real64 * (f(j, 2) + fp(j, 2))
      end do
    end subroutine heun_average

    ! Friction: the velocities of (zeta I + b L(xa)) v = fa into hs(:, :, slot) (the
    ! sweeps' order), started from the history's extrapolation to the next step start
    ! (for Heun's predictor state x(t + dt) as well: the corrector's xa is the
    ! predictor's x* = x(t + dt) + O(dt^2)), and fa replaced by zeta v, the force the
    ! frictionless update would need for the same move (the update x + dtz fa is then
    ! x + dt v).  ahead: the corrector's solve, whose history is one level ahead (the
    ! predictor's solution, at x(t)).
    subroutine friction_solve(xa, fa, slot, ahead)
      real(real64), intent(in) :: xa(n, 2)
      real(real64), intent(inout) :: fa(2, n)
      integer, intent(in) :: slot
      logical, intent(in) :: ahead
      integer :: it
      real(real64) :: res
      if (ahead) then                  ! the levels: spare(1), lvl(1), lvl(2)
        call extrapolate_levels(2 * (n + 1), hs(:, :, spare(1)), hs(:, :, lvl(1)), &
                                hs(:, :, lvl(2)), int(min(3_int64, ctr(c_vhist) + 1)), &
                                hs(:, :, slot))
      else
        call extrapolate_levels(2 * (n + 1), hs(:, :, lvl(1)), hs(:, :, lvl(2)), &
                                hs(:, :, lvl(3)), int(ctr(c_vhist)), hs(:, :, slot))
      end if
      ! (the flags cflag(:, cur) and changes kc(1:nchg) are those of xa's forces, above)
      if (flags_build /= ctr(c_builds)) then
        cfp = contact_set_hash(maxpairs, np, pi, pj, cflag(:, cur), n, lab)
        flags_build = ctr(c_builds)
      else if (nchg /= 0) then                    ! the same list: the changed pairs
        call contact_hash_update(maxpairs, pi, pj, cflag(:, cur), nchg, kc(1:nchg), n, &
                                 lab, cfp)
      end if
      if (.not. ahead) fp_step = cfp
      rows_ok = ctr(c_builds) == rows_build
      if (rows_ok .and. nchg /= 0) &
        call rows_update(n, maxpairs, pi, pj, cflag(:, cur), nchg, kc(1:nchg), zeta, b, &
                         up, dn, ous, ou, ods, od, nc, deg, dg, di, sd, dgmax, rows_ok)
      if (.not. rows_ok) then
        call contacts_from_flags(maxpairs, np, pi, pj, cflag(:, cur), ci, cj, nc)
        call rows_setup(n, nc, ci(1:nc), cj(1:nc), zeta, b, up, dn, ous, ou, ods, od, &
                        deg, dg, di, sd, dgmax)
        rows_build = ctr(c_builds)
      end if
      call solve_rows(n, nc, zeta, b, up, dn, ous, ou, ods, od, dg, di, sd, dgmax, perm, &
                      fa, hs(:, :, slot), cg_tol, cg_maxit, it, res, status)
      ctr(c_cg) = ctr(c_cg) + it
    end subroutine friction_solve

    ! friction_solve for forces fa(n, 2) (Heun's f and fp), through a copy with the
    ! components side by side
    subroutine friction_solve_nk(xa, fa, slot, ahead)
      real(real64), intent(in) :: xa(n, 2)
      real(real64), intent(inout) :: fa(n, 2)
      integer, intent(in) :: slot
      logical, intent(in) :: ahead
      real(real64), allocatable :: f2(:, :)
      f2 = transpose(fa)
      call friction_solve(xa, f2, slot, ahead)
      fa = transpose(f2)
    end subroutine friction_solve_nk

  end subroutine run_steps

  ! The step x += dtz f (Eq. overdamped_dynamics, explicit Euler), with the list's
  ! check in the same pass: over whether a disk has moved more than sqrt(half2) from
  ! xref (the rebuild rule of pyflow_cells), bad = a particle whose displacement is
  ! not finite (NaN or Inf: caught, never carried on; the last such one; bad
  ! unchanged otherwise).  The pass keeps one flag, the max of 0/1 (a compare of
  ! d2 that NaN fails as well), not the largest d2 and the particle: a max of d2 and a
  ! conditional store do not vectorise (21 against 11.5 instructions per disk); the
  ! rare step with a flag set looks again (over and bad as the scalar rule gives,
  ! move_check).  fw is left (f_ext, 0), the next force sum's start (compute_forces
  ! with init = 0), while its lines are at hand.  Its own routine: inside run_steps'
  ! loop, with the friction's state beside it, gfortran kept the loop's operands on
  ! the stack (measured: 30 us per step at N = 14,400).
  pure subroutine euler_move(n, dtz, half2, f_ext, f, fw, xref, x, over, bad)
    integer, intent(in) :: n
    real(real64), intent(in) :: dtz, half2, f_ext, f(n, 2), xref(n, 2)
    real(real64), intent(inout) :: fw(2, 0:n), x(n, 2)
    logical, intent(out) :: over
    integer, intent(inout) :: bad
    real(real64) :: x1, x2, ddx, ddy, d2, flag
    integer :: i
    flag = 0.0_real64
    do i = 1, n
      x1 = x(i, 1) + dtz * f(i, 1)
      x2 = x(i, 2) + dtz * f(i, 2)
      x(i, 1) = x1
      x(i, 2) = x2
      fw(1, i) = f_ext
      fw(2, i) = 0.0_real64
      ddx = x1 - xref(i, 1)
      ddy = x2 - xref(i, 2)
      d2 = ddx * ddx + ddy * ddy
      flag = max(flag, merge(1.0_real64, 0.0_real64, .not. (d2 <= half2)))
    end do
    call move_check(n, 1, n, half2, flag, xref, x, over, bad)
  end subroutine euler_move

  ! euler_move from the forces as compute_forces sums them, fw(2, n) (the plain Euler
  ! step: no copy into f(n, 2)), for the disks i0..i1
  pure subroutine euler_move_w(n, i0, i1, dtz, half2, f_ext, fw, xref, x, over, bad)
    integer, intent(in) :: n, i0, i1
    real(real64), intent(in) :: dtz, half2, f_ext, xref(n, 2)
    real(real64), intent(inout) :: fw(2, 0:n), x(n, 2)
    logical, intent(out) :: over
    integer, intent(inout) :: bad
    real(real64) :: x1, x2, ddx, ddy, d2, flag
    integer :: i
    flag = 0.0_real64
    do i = i0, i1
      x1 = x(i, 1) + dtz * fw(1, i)
      x2 = x(i, 2) + dtz * fw(2, i)
      x(i, 1) = x1
      x(i, 2) = x2
      fw(1, i) = f_ext
      fw(2, i) = 0.0_real64
      ddx = x1 - xref(i, 1)
      ddy = x2 - xref(i, 2)
      d2 = ddx * ddx + ddy * ddy
      flag = max(flag, merge(1.0_real64, 0.0_real64, .not. (d2 <= half2)))
    end do
    call move_check(n, i0, i1, half2, flag, xref, x, over, bad)
  end subroutine euler_move_w

  ! The Euler moves' check when their flag is set: over and bad from the moved x of
  ! the disks i0..i1.
  pure subroutine move_check(n, i0, i1, half2, flag, xref, x, over, bad)
    integer, intent(in) :: n, i0, i1
    real(real64), intent(in) :: half2, flag, xref(n, 2), x(n, 2)
    logical, intent(out) :: over
    integer, intent(inout) :: bad
    real(real64) :: ddx, ddy, d2
    integer :: i
    over = .false.
    if (flag == 0.0_real64) return
    do i = i0, i1                        ! the same d2 from the moved x
      ddx = x(i, 1) - xref(i, 1)
      ddy = x(i, 2) - xref(i, 2)
      d2 = ddx * ddx + ddy * ddy
      if (d2 > half2) over = .true.
      if (.not. (d2 <= huge(1.0_real64))) bad = i
    end do
  end subroutine move_check

  ! The run-time monitors, at sampled states (status 8, 9, 10 of run_steps).
  subroutine monitor(n, x, prm, sw, mon, meas, est, status, bad)
    integer, intent(in) :: n, sw(nsw)
    real(real64), intent(in) :: x(n, 2), prm(nprm), mon(nmon), meas(nmeas)
    real(real64), intent(inout) :: est(nest)
    integer, intent(inout) :: status, bad
    integer :: i, walls, obstacle, pery
    real(real64) :: dx, dy, r2, lim, e, lx, ly, sigma_obs
    lx = prm(p_lx)
    ly = prm(p_ly)
    sigma_obs = prm(p_sigma_obs)
    walls = sw(w_walls)
    obstacle = sw(w_obstacle)
    pery = sw(w_pery)
    if (walls /= 0 .and. mon(o_wall_tol) > 0.0_real64) then
      do i = 1, n
        if (x(i, 2) < -mon(o_wall_tol) .or. x(i, 2) > ly + mon(o_wall_tol)) then
          status = st_wall
          bad = i
          return
        end if
      end do
    end if
    if (obstacle /= 0 .and. mon(o_obstacle_tol) > 0.0_real64 .and. &
        mon(o_obstacle_tol) < 0.5_real64 * sigma_obs) then
      lim = (0.5_real64 * sigma_obs - mon(o_obstacle_tol))**2
      do i = 1, n
        dy = x(i, 2) - 0.5_real64 * ly
        if (pery /= 0 .and. dy > 0.5_real64 * ly) dy = dy - ly
        if (pery /= 0 .and. dy < -0.5_real64 * ly) dy = dy + ly
        dx = x(i, 1) - 0.5_real64 * lx
        if (dx > 0.5_real64 * lx) dx = dx - lx
        if (dx < -0.5_real64 * lx) dx = dx + lx
        r2 = dx * dx + dy * dy
        if (r2 < lim) then
          status = st_obstacle
          bad = i
          return
        end if
      end do
    end if
    e = meas(m_e_pair) + meas(m_e_wall) + meas(m_e_obs)
    ! est(e_energy) is NaN before the first sample
    if (mon(o_energy_jump) > 0.0_real64 .and. est(e_energy) == est(e_energy)) then
      if ((e - est(e_energy)) / n > mon(o_energy_jump)) then
        status = st_energy_jump
        bad = 0
        return
      end if
    end if
    est(e_energy) = e
  end subroutine monitor

end module pyflow_integrate
