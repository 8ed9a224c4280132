! Bubble-bubble viscous friction (Durian's contact dissipation; the paper's stated
! perspective, issue 13): for every disk i, with contacts j at the step's positions
! (r_ij < s_ij),
!     zeta v_i + b sum_j (v_i - v_j) = F_i,
! i.e. (zeta I + b L) v = F, L the Laplacian of the contact graph, both components
! alike.  The matrix is symmetric positive definite for zeta > 0 (L is positive
! semi-definite), so the velocities are found by conjugate gradients, preconditioned by
! its diagonal zeta + b deg_i and warm-started from the caller's v (the previous step's
! velocities).  b = 0 never reaches this module (run_steps keeps today's update).
! No state is kept between calls.
module pyflow_friction
  use pyflow_layout, only: st_ok, st_cg
  implicit none
  private
  public :: contact_graph, solve_velocities, friction_velocities, extrapolate

contains

  ! The pairs of the Verlet list in contact at x (rho = r/s_ij < 1), compacted into
  ! ci(1:nc), cj(1:nc) in the list's order: the edges of L.  Branch-free (each pair
  ! is written at nc + 1 and kept by advancing nc): about half the list's pairs are
  ! contacts, an unpredictable branch.
  subroutine contact_graph(n, x, npmax, npairs, pi, pj, shx, shy, ivs, ci, cj, nc)
    integer, intent(in) :: n, npmax, npairs
    real(8), intent(in) :: x(n, 2), shx(npmax), shy(npmax), ivs(npmax)
    integer, intent(in) :: pi(npmax), pj(npmax)
    integer, intent(out) :: ci(npmax), cj(npmax), nc
    integer :: k, i, j
    real(8) :: dx, dy
    nc = 0
    do k = 1, npairs
      i = pi(k)
      j = pj(k)
      dx = x(i, 1) - x(j, 1) + shx(k)
      dy = x(i, 2) - x(j, 2) + shy(k)
      ci(nc + 1) = i
      cj(nc + 1) = j
      nc = nc + merge(1, 0, (dx * dx + dy * dy) * ivs(k)**2 < 1d0)
    end do
  end subroutine contact_graph

  ! y = (zeta I + b L) p = zeta p + b sum over edges of (p_i - p_j) (to i, minus to j)
  ! over the contact edges (ci, cj); vectors as (2, n), a disk's two components side
  ! by side, so that each edge is one packed load, subtraction and update per disk.
  ! The edges are visited with a stride: consecutive edges of the list share their
  ! first disk, and updating it edge after edge is a chain of dependent loads and
  ! stores that set the product's speed; edges stride apart belong to different disks.
  ! (Measured against a row-wise gather over compressed rows and against summing the
  ! first disk's part in registers, which lost to its branch mispredictions.)
  ! With beta /= 0, p is first updated to z + beta p in the same pass (the
  ! conjugate-gradient direction update fused with the product).
  pure subroutine apply(n, nc, ci, cj, zeta, b, z, beta, p, y)
    integer, intent(in) :: n, nc, ci(nc), cj(nc)
    real(8), intent(in) :: zeta, b, z(2, n), beta
    real(8), intent(inout) :: p(2, n)
    real(8), intent(out) :: y(2, n)
    integer, parameter :: stride = 8
    integer :: i, j, k, s
    real(8) :: g(2)
    if (beta /= 0d0) then
      do i = 1, n
        p(:, i) = z(:, i) + beta * p(:, i)
        y(:, i) = zeta * p(:, i)
      end do
    else
      do i = 1, n
        y(:, i) = zeta * p(:, i)
      end do
    end if
    do s = 1, stride
      do k = s, nc, stride
        i = ci(k)
        j = cj(k)
        g = b * (p(:, i) - p(:, j))
        y(:, i) = y(:, i) + g
        y(:, j) = y(:, j) - g
      end do
    end do
  end subroutine apply

  ! a . c over m components, in four interleaved partial sums: a single running sum
  ! is one long chain of dependent additions (the compiler may not reorder them
  ! without fast-math), and the solve's time went to those chains.  The order is
  ! fixed, so the result is reproducible bit for bit.
  pure function dot(m, a, c) result(s)
    integer, intent(in) :: m
    real(8), intent(in) :: a(m), c(m)
    real(8) :: s, s1, s2, s3, s4
    integer :: i, m4
    s1 = 0d0; s2 = 0d0; s3 = 0d0; s4 = 0d0
    m4 = m - mod(m, 4)
    do i = 1, m4, 4
      s1 = s1 + a(i) * c(i)
      s2 = s2 + a(i + 1) * c(i + 1)
      s3 = s3 + a(i + 2) * c(i + 2)
      s4 = s4 + a(i + 3) * c(i + 3)
    end do
    do i = m4 + 1, m
      s1 = s1 + a(i) * c(i)
    end do
    s = (s1 + s2) + (s3 + s4)
  end function dot

  ! One conjugate-gradient update, x += al p, r -= al q, z = di r, returning r . r and
  ! r . z from the same pass, in interleaved partial sums as dot.
  pure subroutine update(n, al, p, q, di, x, r, z, rr, rz)
    integer, intent(in) :: n
    real(8), intent(in) :: al, p(2, n), q(2, n), di(n)
    real(8), intent(inout) :: x(2, n), r(2, n), z(2, n)
    real(8), intent(out) :: rr, rz
    real(8) :: a1(2), a2(2), c1(2), c2(2)
    integer :: i, n2
    a1 = 0d0; a2 = 0d0; c1 = 0d0; c2 = 0d0
    n2 = n - mod(n, 2)
    do i = 1, n2, 2
      x(:, i) = x(:, i) + al * p(:, i)
      r(:, i) = r(:, i) - al * q(:, i)
      z(:, i) = di(i) * r(:, i)
      a1 = a1 + r(:, i) * r(:, i)
      c1 = c1 + r(:, i) * z(:, i)
      x(:, i + 1) = x(:, i + 1) + al * p(:, i + 1)
      r(:, i + 1) = r(:, i + 1) - al * q(:, i + 1)
      z(:, i + 1) = di(i + 1) * r(:, i + 1)
      a2 = a2 + r(:, i + 1) * r(:, i + 1)
      c2 = c2 + r(:, i + 1) * z(:, i + 1)
    end do
    do i = n2 + 1, n
      x(:, i) = x(:, i) + al * p(:, i)
      r(:, i) = r(:, i) - al * q(:, i)
      z(:, i) = di(i) * r(:, i)
      a1 = a1 + r(:, i) * r(:, i)
      c1 = c1 + r(:, i) * z(:, i)
    end do
    rr = (a1(1) + a2(1)) + (a1(2) + a2(2))
    rz = (c1(1) + c2(1)) + (c1(2) + c2(2))
  end subroutine update

  ! Solve (zeta I + b L) v = f by conjugate gradients preconditioned with the diagonal
  ! zeta + b deg_i, from the given v (the caller's guess), until ||f - A v|| <=
  ! tol ||f|| (2-norm over all 2n components).  The recurrence's residual drifts from
  ! the true one by about iters eps kappa ||f|| (kappa <= 1 + 2 b deg_max / zeta); where
  ! that could reach a tenth of the target the true residual is recomputed and the
  ! iteration restarted from it, so the stop is always on the true residual to 10%.
  ! iters: matrix-vector products of the iteration (the residual checks excluded).
  ! status st_cg: not converged within maxit iterations (v is the last iterate; the
  ! caller does not take the step).  A non-finite f is passed through (v = f / diag)
  ! for the caller's non-finite check to name the particle.
  subroutine solve_velocities(n, nc, ci, cj, zeta, b, f, v, tol, maxit, iters, status)
    integer, intent(in) :: n, nc, ci(nc), cj(nc), maxit
    real(8), intent(in) :: zeta, b, f(n, 2), tol
    real(8), intent(inout) :: v(n, 2)
    integer, intent(out) :: iters, status
    integer :: i, k, m
    real(8) :: fn2, target2, rz, rzn, rr, pq, al, beta, kappa
    logical :: verified
    ! (2, n) working copies: rhs, solution, residual, preconditioned residual,
    ! direction, product; dg the diagonal, di its inverse
    real(8), allocatable :: fb(:, :), x(:, :), r(:, :), z(:, :), p(:, :), q(:, :), &
                            dg(:), di(:)
    status = st_ok
    iters = 0
    m = 2 * n
    allocate (dg(n), di(n))
    allocate (fb(2, n), x(2, n), r(2, n), z(2, n), p(2, n), q(2, n))
    dg = zeta
    do k = 1, nc
      dg(ci(k)) = dg(ci(k)) + b
      dg(cj(k)) = dg(cj(k)) + b
    end do
    kappa = 1d0 + 2d0 * (maxval(dg) - zeta) / zeta
    do i = 1, n
      di(i) = 1d0 / dg(i)
      fb(1, i) = f(i, 1)
      fb(2, i) = f(i, 2)
      x(1, i) = v(i, 1)
      x(2, i) = v(i, 2)
    end do
    fn2 = dot(m, fb, fb)
    if (.not. (fn2 <= huge(1d0))) then
      v(:, 1) = f(:, 1) * di
      v(:, 2) = f(:, 2) * di
      return
    end if
    if (fn2 == 0d0) then
      v = 0d0
      return
    end if
    target2 = tol * tol * fn2
    verified = .false.
    outer: do                                   ! restarts on the true residual
      if (verified) exit outer
      call apply(n, nc, ci, cj, zeta, b, z, 0d0, x, q)
      do i = 1, n
        r(:, i) = fb(:, i) - q(:, i)
        z(:, i) = di(i) * r(:, i)
        p(:, i) = z(:, i)
      end do
      rr = dot(m, r, r)
      if (rr <= target2) exit outer
      if (iters >= maxit) then
        status = st_cg
        exit outer
      end if
      rz = dot(m, r, z)
      beta = 0d0
      do while (iters < maxit)
        call apply(n, nc, ci, cj, zeta, b, z, beta, p, q)
        iters = iters + 1
        pq = dot(m, p, q)
        al = rz / pq
        call update(n, al, p, q, di, x, r, z, rr, rzn)
        if (rr <= target2) then
          verified = iters * epsilon(1d0) * kappa < 0.1d0 * tol
          exit
        end if
        beta = rzn / rz
        rz = rzn
      end do
    end do outer
    do i = 1, n
      v(i, 1) = x(1, i)
      v(i, 2) = x(2, i)
    end do
  end subroutine solve_velocities

  ! The solve's start: the extrapolation to the next step start of the h (0 to 3)
  ! levels of velocities in hist (newest first, one step apart): quadratic from three,
  ! linear from two, the last from one, zero from none.  Quadratic is O(dt^3) from the
  ! solution (measured 2.5e-8 relative at phi = 1.2, f_ext = 1e-3, b = zeta, against
  ! 1e-6 for linear and 3e-4 for the last velocities alone).  The one definition:
  ! run_steps and Simulation.velocities call it.
  subroutine extrapolate(n, hist, h, sol)
    integer, intent(in) :: n, h
    real(8), intent(in) :: hist(n, 2, 3)
    real(8), intent(out) :: sol(n, 2)
!f2py integer intent(hide), depend(hist) :: n = shape(hist, 0)
    select case (h)
    case (3:)
      sol = 3d0 * (hist(:, :, 1) - hist(:, :, 2)) + hist(:, :, 3)
    case (2)
      sol = 2d0 * hist(:, :, 1) - hist(:, :, 2)
    case (1)
      sol = hist(:, :, 1)
    case default
      sol = 0d0
    end select
  end subroutine extrapolate

  ! The velocities of the friction model at the state x for the forces f (Python's
  ! Simulation.velocities and the tests): contacts from the list, then the solve from
  ! the given v.  status st_cg as above.
  subroutine friction_velocities(n, x, npmax, npairs, pi, pj, shx, shy, ivs, zeta, b, &
                                 f, v, tol, maxit, iters, status)
    integer, intent(in) :: n, npmax, npairs, maxit
    real(8), intent(in) :: x(n, 2), shx(npmax), shy(npmax), ivs(npmax), zeta, b, tol
    integer, intent(in) :: pi(npmax), pj(npmax)
    real(8), intent(in) :: f(n, 2)
    real(8), intent(inout) :: v(n, 2)
    integer, intent(out) :: iters, status
!f2py integer intent(hide), depend(x) :: n = shape(x, 0)
!f2py integer intent(hide), depend(pi) :: npmax = len(pi)
    integer, allocatable :: ci(:), cj(:)
    integer :: nc
    allocate (ci(npmax), cj(npmax))
    call contact_graph(n, x, npmax, npairs, pi, pj, shx, shy, ivs, ci, cj, nc)
    call solve_velocities(n, nc, ci(1:nc), cj(1:nc), zeta, b, f, v, tol, maxit, iters, &
                          status)
  end subroutine friction_velocities

end module pyflow_friction
