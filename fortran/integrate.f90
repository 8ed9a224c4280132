! Explicit Euler integration of the overdamped dynamics (paper, Eq. overdamped_dynamics):
!   r_i(t + dt) = r_i(t) + (dt / zeta) f_i(t)
! many steps per call, with the Verlet list rebuilt inside the loop whenever the
! largest displacement since the last build exceeds skin/2, and the requested
! measurements taken every sample_every steps.
!
! All state lives in the caller's arrays (nothing is kept between calls):
!   x(n,2)     positions, x only locally unwrapped (wrapped into [0, lx) at each build)
!   img(n)     periods crossed: the unwrapped x is x + img lx
!   xref(n,2)  positions at the last build (the list is a function of xref alone)
!   xs(n,2)    unwrapped positions at the last sample
!   ctr(5)     1 step count, 2 step of the last sample (-1: none), 3 build needed (0/1),
!              4 number of builds so far, 5 pairs in the current list
! The trajectory does not depend on how the steps are split into calls nor on the
! sampling: measurements use their own force evaluation and never feed the update.
module pyflow_integrate
  use pyflow_cells, only: wrap_x, build_list
  use pyflow_forces, only: compute_forces, nmeas
  implicit none
  private
  public :: run_euler, nsq

  ! samples(:, k) layout: 1 step, 2 largest displacement since the previous sample,
  ! 3..14 the measurements of pyflow_forces (meas(1:12)).
  integer, parameter :: nsq = 2 + nmeas

contains

  ! status: 0 done; 1 list capacity too small (npairs = size needed; the state is
  ! consistent, grow the list and call again for the remaining steps); 2 non-finite
  ! position (bad = particle); 3 box too short for the list cutoff; 4 coincident
  ! particles; 5 particle at the obstacle centre; 6 sample capacity too small.
  ! steps_done counts the steps taken in this call.
  subroutine run_euler(n, x, img, xref, xs, d, lx, ly, w, sigma_obs, kw, alpha, eps, &
                       f_ext, zeta, dt, skin, mode, walls, obstacle, maxpairs, pi, pj, &
                       shx, ivs, ctr, nsteps, sample_every, nsmp, f, samples, nsampled, &
                       steps_done, npairs, status, bad)
    integer, intent(in) :: n, maxpairs, mode, walls, obstacle, nsmp
    real(8), intent(inout) :: x(n, 2), xref(n, 2), xs(n, 2)
    integer, intent(inout) :: img(n)
    real(8), intent(in) :: d(n), lx, ly, w, sigma_obs, kw, alpha, eps, f_ext, zeta, dt, skin
    integer, intent(inout) :: pi(maxpairs), pj(maxpairs)
    real(8), intent(inout) :: shx(maxpairs), ivs(maxpairs)
    integer(8), intent(inout) :: ctr(5)
    integer(8), intent(in) :: nsteps, sample_every
    real(8), intent(inout) :: f(n, 2)
    real(8), intent(out) :: samples(14, nsmp)   ! 14 = nsq (f2py needs a literal)
    integer, intent(out) :: nsampled, npairs, status, bad
    integer(8), intent(out) :: steps_done
    real(8) :: meas(nmeas), dtz, half2, dmax2, d2, ddx, ddy, x1, x2, ux
    integer :: i, np
    real(8), allocatable :: work(:, :)

    status = 0
    bad = 0
    nsampled = 0
    steps_done = 0
    np = int(ctr(5))
    npairs = np
    samples = 0d0
    allocate (work(maxpairs, 2))
    dtz = dt / zeta
    half2 = (0.5d0 * skin)**2

    do
      if (ctr(3) /= 0) then
        call wrap_x(n, x, img, lx)
        xref = x
        call build_list(n, xref, d, lx, ly, skin, maxpairs, pi, pj, shx, ivs, &
                        npairs, status, bad)
        if (status /= 0) return
        np = npairs
        ctr(5) = np
        ctr(3) = 0
        ctr(4) = ctr(4) + 1
      end if

      if (sample_every > 0) then
        if (mod(ctr(1), sample_every) == 0 .and. ctr(1) /= ctr(2)) then
          if (nsampled >= nsmp) then
            status = 6
            return
          end if
          call compute_forces(n, x, maxpairs, np, pi, pj, shx, ivs, lx, ly, w, &
                              sigma_obs, kw, alpha, eps, f_ext, mode, walls, &
                              obstacle, 1, work, f, meas, status, bad)
          if (status /= 0) return
          dmax2 = 0d0
          do i = 1, n
            ux = x(i, 1) + img(i) * lx
            d2 = (ux - xs(i, 1))**2 + (x(i, 2) - xs(i, 2))**2
            if (d2 > dmax2) dmax2 = d2
            xs(i, 1) = ux
            xs(i, 2) = x(i, 2)
          end do
          nsampled = nsampled + 1
          samples(1, nsampled) = real(ctr(1), 8)
          samples(2, nsampled) = sqrt(dmax2)
          samples(3:nsq, nsampled) = meas
          ctr(2) = ctr(1)
        end if
      end if

      if (steps_done >= nsteps) exit

      call compute_forces(n, x, maxpairs, np, pi, pj, shx, ivs, lx, ly, w, sigma_obs, &
                          kw, alpha, eps, f_ext, mode, walls, obstacle, 0, work, f, meas, &
                          status, bad)
      if (status /= 0) return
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
      ctr(1) = ctr(1) + 1
      steps_done = steps_done + 1
      if (bad /= 0) then
        status = 2
        return
      end if
      if (dmax2 > half2) ctr(3) = 1
    end do
  end subroutine run_euler

end module pyflow_integrate
