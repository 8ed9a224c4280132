! Integration of the overdamped dynamics (paper, Eq. overdamped_dynamics) by explicit
! Euler, the paper's method,
!   r_i(t + dt) = r_i(t) + (dt / zeta) f_i(t),
! or by Heun's second-order method (for the accuracy study), many steps per call, with the Verlet list rebuilt inside the loop whenever the
! largest displacement since the last build exceeds skin/2, and the requested
! measurements taken every sample_every steps.
!
! All state lives in the caller's arrays (nothing is kept between calls):
!   x(n,2)     positions, x only locally unwrapped (wrapped into [0, lx) at each build)
!   img(n,2)   periods crossed: the unwrapped x is x + img(:,1) lx (y: img(:,2) ly,
!              in the y-periodic bulk box only)
!   xref(n,2)  positions at the last build (the list is a function of xref alone)
!   xs(n,2)    unwrapped positions at the last sample
!   ctr(5)     1 step count, 2 step of the last sample (-1: none), 3 build needed (0/1),
!              4 number of builds so far, 5 pairs in the current list
! The trajectory does not depend on how the steps are split into calls nor on the
! sampling: measurements use their own force evaluation and never feed the update.
module pyflow_integrate
  use pyflow_cells, only: wrap_x, build_list
  use pyflow_forces, only: compute_forces, sample_state, boundary_substep, nmeas
  implicit none
  private
  public :: run_steps, nsq

  ! samples(:, k) layout: 1 step, 2 largest displacement since the previous sample,
  ! 3..14 the measurements of pyflow_forces (meas(1:12)).
  integer, parameter :: nsq = 2 + nmeas

contains

  ! status: 0 done; 1 list capacity too small (npairs = size needed; the state is
  ! consistent, grow the list and call again for the remaining steps); 2 non-finite
  ! position (bad = particle); 3 box too short for the list cutoff; 4 coincident
  ! particles; 5 particle at the obstacle centre; 6 sample capacity too small;
  ! 8 a particle beyond a wall's outer face by more than mon(1); 9 a particle deeper
  ! than mon(2) inside the obstacle; 10 the energy rose by more than mon(3) per particle
  ! between two samples.  For 8-10 bad = particle (0 for 10), and the sampled state
  ! is the state at the step ctr(1).  11: split /= 0 with method /= 1 (refused).
  ! method: 1 explicit Euler, 2 Heun (explicit trapezoid, second order):
  !   r* = r + dt f(r)/zeta,  r(t+dt) = r + dt (f(r) + f(r*)) / (2 zeta).
  ! mon(1:3): the monitor tolerances (<= 0 switches one off); est(1): the energy of the
  ! previous sample (NaN: none); est(2): the skin in force when a Heun predictor
  ! outran a fresh list (0: the nominal skin); est(3): 1 while a build with that
  ! enlarged skin is pending (it survives a list-growth retry); all kept by the caller.
  ! (In the transient from a Poisson start one predictor step can move a disk farther
  ! than skin/2; the list is then rebuilt with a skin 2.5 times that move, and the next
  ! ordinary rebuild returns to the nominal skin.)
  ! pairy /= 0: pairs interact through the y boundary (minimum image in y) although
  ! walls confine (the seed-code scene); split /= 0: walls and obstacle act as a
  ! sub-step after the pair step (pyflow_forces boundary_substep; Euler only).
  ! steps_done counts the steps taken in this call.
  subroutine run_steps(n, x, img, xref, xs, d, lx, ly, w, sigma_obs, kw, alpha, eps, &
                       f_ext, zeta, dt, skin, mode, walls, obstacle, pery, pairy, split, &
                       method, mon, est, maxpairs, pi, pj, shx, shy, ivs, ctr, nsteps, sample_every, &
                       nsmp, f, samples, nsampled, steps_done, npairs, status, bad)
    integer, intent(in) :: n, maxpairs, mode, walls, obstacle, pery, pairy, split, method
    integer, intent(in) :: nsmp
    real(8), intent(inout) :: x(n, 2), xref(n, 2), xs(n, 2)
    integer, intent(inout) :: img(n, 2)
    real(8), intent(in) :: d(n), lx, ly, w, sigma_obs, kw, alpha, eps, f_ext, zeta, dt, skin
    real(8), intent(in) :: mon(3)
    real(8), intent(inout) :: est(3)
    integer, intent(inout) :: pi(maxpairs), pj(maxpairs)
    real(8), intent(inout) :: shx(maxpairs), shy(maxpairs), ivs(maxpairs)
    integer(8), intent(inout) :: ctr(5)
    integer(8), intent(in) :: nsteps, sample_every
    real(8), intent(inout) :: f(n, 2)
    real(8), intent(out) :: samples(14, nsmp)   ! 14 = nsq (f2py needs a literal)
    integer, intent(out) :: nsampled, npairs, status, bad
    integer(8), intent(out) :: steps_done
    real(8) :: meas(nmeas), dtz, half2, dmax2, d2, ddx, ddy, x1, x2, ux, uy, sk
    real(8) :: cf(3)
    integer :: i, np, perl, wstep, ostep
    logical :: fresh, enlarge
    real(8), allocatable :: work(:, :), xp(:, :), fp(:, :)

    status = 0
    bad = 0
    nsampled = 0
    steps_done = 0
    np = int(ctr(5))
    npairs = np
    samples = 0d0
    allocate (work(maxpairs, 2))
    if (method == 2) allocate (xp(n, 2), fp(n, 2))
    if (split /= 0 .and. method /= 1) then
      status = 11
      return
    end if
    dtz = dt / zeta
    perl = max(pery, pairy)            ! the list sees the y images
    wstep = walls                      ! walls and obstacle in the force of the step
    ostep = obstacle
    if (split /= 0) then
      wstep = 0
      ostep = 0
    end if
    sk = skin
    if (est(2) > 0d0) sk = est(2)
    half2 = (0.5d0 * sk)**2
    fresh = .false.
    enlarge = est(3) /= 0d0

    do
      if (ctr(3) /= 0) then
        if (.not. enlarge .and. est(2) > 0d0) then   ! back to the nominal skin
          est(2) = 0d0
          sk = skin
          half2 = (0.5d0 * sk)**2
        end if
        call wrap_x(n, x, img, lx, ly, pery)
        xref = x
        call build_list(n, xref, d, lx, ly, sk, perl, maxpairs, pi, pj, shx, shy, ivs, &
                        npairs, status, bad)
        if (status /= 0) return          ! (est(3) still says which skin to retry with)
        enlarge = .false.
        est(3) = 0d0
        np = npairs
        ctr(5) = np
        ctr(3) = 0
        ctr(4) = ctr(4) + 1
        fresh = .true.
      end if

      if (sample_every > 0) then
        if (mod(ctr(1), sample_every) == 0 .and. ctr(1) /= ctr(2)) then
          if (nsampled >= nsmp) then
            status = 6
            return
          end if
          call sample_state(n, x, maxpairs, np, pi, pj, shx, shy, ivs, lx, ly, w, &
                            sigma_obs, kw, alpha, eps, f_ext, mode, walls, obstacle, &
                            pery, split, dtz, work, f, meas, status, bad)
          if (status /= 0) return
          call monitor(n, x, lx, ly, sigma_obs, walls, obstacle, pery, mon, meas, est, &
                       status, bad)
          if (status /= 0) return
          dmax2 = 0d0
          do i = 1, n
            ux = x(i, 1) + img(i, 1) * lx
            uy = x(i, 2) + img(i, 2) * ly
            d2 = (ux - xs(i, 1))**2 + (uy - xs(i, 2))**2
            if (d2 > dmax2) dmax2 = d2
            xs(i, 1) = ux
            xs(i, 2) = uy
          end do
          nsampled = nsampled + 1
          samples(1, nsampled) = real(ctr(1), 8)
          samples(2, nsampled) = sqrt(dmax2)
          samples(3:nsq, nsampled) = meas
          ctr(2) = ctr(1)
        end if
      end if

      if (steps_done >= nsteps) exit

      call compute_forces(n, x, maxpairs, np, pi, pj, shx, shy, ivs, lx, ly, w, sigma_obs, &
                          kw, alpha, eps, f_ext, mode, wstep, ostep, pery, 0, work, f, &
                          meas, status, bad)
      if (status /= 0) return
      if (method == 2) then
        ! predictor; its forces need the list valid at r*, so a predictor that leaves
        ! the skin triggers a rebuild first (and is an error right after one)
        dmax2 = 0d0
        do i = 1, n
          xp(i, 1) = x(i, 1) + dtz * f(i, 1)
          xp(i, 2) = x(i, 2) + dtz * f(i, 2)
          d2 = (xp(i, 1) - xref(i, 1))**2 + (xp(i, 2) - xref(i, 2))**2
          if (d2 > dmax2) dmax2 = d2
          if (.not. (d2 <= huge(1d0))) bad = i
        end do
        if (bad /= 0) then
          status = 2
          return
        end if
        if (dmax2 > half2) then
          if (fresh) then
            est(2) = max(skin, 2.5d0 * sqrt(dmax2))
            sk = est(2)
            half2 = (0.5d0 * sk)**2
            enlarge = .true.
            est(3) = 1d0
          end if
          ctr(3) = 1
          cycle
        end if
        call compute_forces(n, xp, maxpairs, np, pi, pj, shx, shy, ivs, lx, ly, w, &
                            sigma_obs, kw, alpha, eps, f_ext, mode, walls, obstacle, pery, &
                            0, work, fp, meas, status, bad)
        if (status /= 0) return
        do i = 1, n
          f(i, 1) = 0.5d0 * (f(i, 1) + fp(i, 1))
          f(i, 2) = 0.5d0 * (f(i, 2) + fp(i, 2))
        end do
      end if
      dmax2 = 0d0
      do i = 1, n
        x1 = x(i, 1) + dtz * f(i, 1)
        x2 = x(i, 2) + dtz * f(i, 2)
        x(i, 1) = x1
        x(i, 2) = x2
        ddx = x1 - xref(i, 1)
        ddy = x2 - xref(i, 2)
        d2 = ddx * ddx + ddy * ddy
        if (d2 > dmax2) dmax2 = d2
        if (.not. (d2 <= huge(1d0))) bad = i   ! NaN or Inf: caught, never carried on
      end do
      if (split /= 0 .and. bad == 0) then
        call boundary_substep(n, x, lx, ly, w, sigma_obs, kw, dtz, walls, obstacle, cf, &
                              status, bad)
        if (status /= 0) return
        dmax2 = 0d0
        do i = 1, n
          d2 = (x(i, 1) - xref(i, 1))**2 + (x(i, 2) - xref(i, 2))**2
          if (d2 > dmax2) dmax2 = d2
        end do
      end if
      ctr(1) = ctr(1) + 1
      steps_done = steps_done + 1
      fresh = .false.
      if (bad /= 0) then
        status = 2
        return
      end if
      if (dmax2 > half2) ctr(3) = 1
    end do
  end subroutine run_steps

  ! The run-time monitors, at sampled states (status 8, 9, 10 of run_steps).
  subroutine monitor(n, x, lx, ly, sigma_obs, walls, obstacle, pery, mon, meas, est, &
                     status, bad)
    integer, intent(in) :: n, walls, obstacle, pery
    real(8), intent(in) :: x(n, 2), lx, ly, sigma_obs, mon(3), meas(nmeas)
    real(8), intent(inout) :: est(1)
    integer, intent(inout) :: status, bad
    integer :: i
    real(8) :: dx, dy, r2, lim, e
    if (walls /= 0 .and. mon(1) > 0d0) then
      do i = 1, n
        if (x(i, 2) < -mon(1) .or. x(i, 2) > ly + mon(1)) then
          status = 8
          bad = i
          return
        end if
      end do
    end if
    if (obstacle /= 0 .and. mon(2) > 0d0 .and. mon(2) < 0.5d0 * sigma_obs) then
      lim = (0.5d0 * sigma_obs - mon(2))**2
      do i = 1, n
        dy = x(i, 2) - 0.5d0 * ly
        if (pery /= 0 .and. dy > 0.5d0 * ly) dy = dy - ly
        if (pery /= 0 .and. dy < -0.5d0 * ly) dy = dy + ly
        dx = x(i, 1) - 0.5d0 * lx
        if (dx > 0.5d0 * lx) dx = dx - lx
        if (dx < -0.5d0 * lx) dx = dx + lx
        r2 = dx * dx + dy * dy
        if (r2 < lim) then
          status = 9
          bad = i
          return
        end if
      end do
    end if
    e = meas(1) + meas(2) + meas(3)
    if (mon(3) > 0d0 .and. est(1) == est(1)) then     ! est(1) is NaN before the first sample
      if ((e - est(1)) / n > mon(3)) then
        status = 10
        bad = 0
        return
      end if
    end if
    est(1) = e
  end subroutine monitor

end module pyflow_integrate
