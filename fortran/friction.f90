! Bubble-bubble viscous friction (Durian's contact dissipation; the paper's stated
! perspective): for every disk i, with contacts j at the step's positions
! (r_ij < s_ij),
!     zeta v_i + b sum_j (v_i - v_j) = F_i,
! i.e. (zeta I + b L) v = F, L the Laplacian of the contact graph, both components
! alike.  The matrix is symmetric positive definite for zeta > 0 (L is positive
! semi-definite), so the velocities are found by conjugate gradients, preconditioned by
! symmetric Gauss-Seidel (in Eisenstat's form) and warm-started from the caller's v
! (the extrapolation of the previous steps' velocities).  b = 0 never reaches this
! module (run_steps keeps today's update).
! No state is kept between calls.
module pyflow_friction
  use, intrinsic :: iso_fortran_env, only: real64, int64, int32
  use pyflow_layout, only: st_ok, st_cg, st_layout, hash_mod, nprm, p_zeta, p_b, p_cg_tol, &
    nsw, w_cg_maxit
  implicit none
  private
  public :: contact_graph, contacts_from_flags, rows_setup, rows_update, solve_rows, &
            solve_velocities, friction_velocities, sweep_order, sweep_order_ranks, &
            extrapolate, extrapolate_levels, level_shift, contact_set_hash, &
            contact_hash_update, rows_of_contacts, wl
  integer, parameter :: wl = 5          ! contact slots per disk and direction (ELL rows)
  integer, parameter :: sgs_stride = 16 ! the sweeps' order (rows_setup)

contains

  ! The pairs of the Verlet list in contact at x (rho = r/s_ij < 1, rho computed as
  ! the forces compute it), compacted into
  ! ci(1:nc), cj(1:nc) in the list's order: the edges of L.  Branch-free (each pair
  ! is written at nc + 1 and kept by advancing nc): about half the list's pairs are
  ! contacts, an unpredictable branch.
  subroutine contact_graph(n, x, npmax, npairs, pi, pj, shx, shy, ivs, ci, cj, nc)
    integer, intent(in) :: n, npmax, npairs
    real(real64), intent(in) :: x(n, 2), shx(npmax), shy(npmax), ivs(npmax)
    integer, intent(in) :: pi(npmax), pj(npmax)
    integer, intent(out) :: ci(npmax), cj(npmax), nc
    integer :: k, i, j
    real(real64) :: dx, dy
    nc = 0
    do k = 1, npairs
      i = pi(k)
      j = pj(k)
      dx = x(i, 1) - x(j, 1) + shx(k)
      dy = x(i, 2) - x(j, 2) + shy(k)
      ci(nc + 1) = i
      cj(nc + 1) = j
      nc = nc + merge(1, 0, sqrt((dx * dx + dy * dy) * (ivs(k) * ivs(k))) < 1.0_real64)
    end do
  end subroutine contact_graph

  ! The fingerprint h (contact_set_hash) of the contacts flag, from h of the contacts
  ! of the same list before the pairs kc(1:nchg) changed (pyflow_forces
  ! compute_forces' flags): their hashes added or taken away.
  pure subroutine contact_hash_update(npmax, pi, pj, flag, nchg, kc, n, lab, h)
    integer, intent(in) :: npmax, pi(npmax), pj(npmax), nchg, kc(nchg), n, lab(n)
    logical(1), intent(in) :: flag(npmax)
    integer(int64), intent(inout) :: h
    integer :: c, k
    do c = 1, nchg
      k = kc(c)
      if (flag(k)) then
        h = mod(h + pair_hash(lab(pi(k)), lab(pj(k))), hash_mod)
      else
        h = mod(h + (hash_mod - pair_hash(lab(pi(k)), lab(pj(k)))), hash_mod)
      end if
    end do
  end subroutine contact_hash_update

  ! A fingerprint of a set of contacts: the sum of pair_hash over its pairs modulo
  ! hash_mod, whatever their order in the list.  run_steps keeps it in the state to
  ! tell whether the contacts of a step are those of the step before, across calls.
  ! The pairs by their disks' labels lab (the storage slot's label,
  ! pyflow.engine.order): a re-sort of the storage changes no fingerprint.
  pure integer(int64) function contact_set_hash(npmax, npairs, pi, pj, flag, n, lab) &
      result(h)
    integer, intent(in) :: npmax, npairs, pi(npmax), pj(npmax), n, lab(n)
    logical(1), intent(in) :: flag(npmax)
    integer :: k
    h = 0
    do k = 1, npairs
      if (flag(k)) h = mod(h + pair_hash(lab(pi(k)), lab(pj(k))), hash_mod)
    end do
  end function contact_set_hash

  ! The hash of the pair of disks i, j (either order), in [0, hash_mod): a product of
  ! two affine maps of the indices, no product above 2^62.
  pure integer(int64) function pair_hash(i, j)
    integer, intent(in) :: i, j
    integer(int64) :: lo, hi
    lo = min(i, j)
    hi = max(i, j)
    pair_hash = mod(mod(lo * 48271_int64 + 11_int64, hash_mod) * &
                    mod(hi * 69621_int64 + 7_int64, hash_mod), hash_mod)
  end function pair_hash

  ! The same edges from the contact flags of the list (pyflow_forces compute_forces'
  ! flags: a pair is in contact exactly when u = 1 - rho > 0, contact_graph's rho < 1),
  ! which needs no distances.  Used by run_steps for a fresh build of the rows (the
  ! first solve on a list, or when rows_update refuses) and by rows_of_contacts.
  pure subroutine contacts_from_flags(npmax, npairs, pi, pj, flag, ci, cj, nc)
    integer, intent(in) :: npmax, npairs, pi(npmax), pj(npmax)
    logical(1), intent(in) :: flag(npmax)
    integer, intent(out) :: ci(npmax), cj(npmax), nc
    integer :: k
    nc = 0
    do k = 1, npairs
      ci(nc + 1) = pi(k)
      cj(nc + 1) = pj(k)
      nc = nc + merge(1, 0, flag(k))
    end do
  end subroutine contacts_from_flags

  ! The start of an iteration in one pass: r = f - (zeta I + b L) x and rr = r . r,
  ! the product gathered over the contact rows (contact_rows; x(:, n + 1) and
  ! yw(:, n + 1) the padding's zeros), and at the same disk the forward sweep of r
  ! (sweep_fwd): rh = sd (D + E)^(-1) r, the transformed residual, rrh = rh . rh.
  ! Every disk's gathers are the same 3 wl loads, no scatter.
  pure subroutine residual_fwd(n, m, up, dn, ous, ou, ods, od, b, dg, di, sd, f, x, yw, &
                               rh, rr, rrh)
    integer, intent(in) :: n, m, up(wl, n), dn(wl, n), ous(n + 1), ou(m), ods(n + 1), &
                           od(m)
    real(real64), intent(in) :: b, dg(n), di(n), sd(n), f(2, n), x(2, n + 1)
    real(real64), intent(out) :: yw(2, n + 1), rh(2, n), rr, rrh
    integer :: i, k, k1, k2, k3, k4, k5, l1, l2, l3, l4, l5
    real(real64) :: s1, s2, g1, g2, r1, r2, y1, y2, a1, a2, c1, c2
    a1 = 0.0_real64
    a2 = 0.0_real64
    c1 = 0.0_real64
    c2 = 0.0_real64
    yw(:, n + 1) = 0.0_real64
    do i = 1, n                ! (components as scalars: see sweep_back)
      k1 = up(1, i)
      k2 = up(2, i)
      k3 = up(3, i)
      k4 = up(4, i)
      k5 = up(5, i)
      l1 = dn(1, i)
      l2 = dn(2, i)
      l3 = dn(3, i)
      l4 = dn(4, i)
      l5 = dn(5, i)
      s1 = (((x(1, k1) + x(1, k2)) + (x(1, k3) + x(1, k4))) + x(1, k5)) + &
           (((x(1, l1) + x(1, l2)) + (x(1, l3) + x(1, l4))) + x(1, l5))
      s2 = (((x(2, k1) + x(2, k2)) + (x(2, k3) + x(2, k4))) + x(2, k5)) + &
           (((x(2, l1) + x(2, l2)) + (x(2, l3) + x(2, l4))) + x(2, l5))
      g1 = ((yw(1, l1) + yw(1, l2)) + (yw(1, l3) + yw(1, l4))) + yw(1, l5)
      g2 = ((yw(2, l1) + yw(2, l2)) + (yw(2, l3) + yw(2, l4))) + yw(2, l5)
      do k = ous(i), ous(i + 1) - 1
        s1 = s1 + x(1, ou(k))
        s2 = s2 + x(2, ou(k))
      end do
      do k = ods(i), ods(i + 1) - 1
        s1 = s1 + x(1, od(k))
        s2 = s2 + x(2, od(k))
        g1 = g1 + yw(1, od(k))
        g2 = g2 + yw(2, od(k))
      end do
      r1 = f(1, i) - (dg(i) * x(1, i) - b * s1)
      r2 = f(2, i) - (dg(i) * x(2, i) - b * s2)
      a1 = a1 + r1 * r1
      a2 = a2 + r2 * r2
      y1 = (r1 + b * g1) * di(i)
      y2 = (r2 + b * g2) * di(i)
      yw(1, i) = y1
      yw(2, i) = y2
      y1 = sd(i) * y1
      y2 = sd(i) * y2
      rh(1, i) = y1
      rh(2, i) = y2
      c1 = c1 + y1 * y1
      c2 = c2 + y2 * y2
    end do
    rr = a1 + a2
    rrh = c1 + c2
  end subroutine residual_fwd

  ! The contacts as rows: up(:, i) the disks k > i in contact with i, dn(:, i) those
  ! k < i, each in wl slots padded with the zero slot n + 1 (ELL rows: every disk's
  ! gather is the same wl loads, with no loop exit to mispredict; at phi = 1.2 a disk
  ! has 0 to 6 contacts above it, 1% more than 5, and a loop over its own count made
  ! an iteration twice as slow), those beyond wl in the overflow rows
  ! ou(ous(i):ous(i+1)-1), od(ods(i):...).  i, k: positions in the sweep order
  ! (rows_setup).  dg the diagonal zeta + b deg_i, deg_i the number of contacts of i.
  ! In this order this splits A = zeta I + b L into D + E + E^T, E strictly lower
  ! (E_ik = -b for k in dn(:, i)), the splitting the symmetric Gauss-Seidel
  ! preconditioner is built on.
  ! Each row is in ascending order (its wl first in the slots, the rest in its
  ! overflow): the layout is a function of the contact set alone, whatever the order
  ! of the pairs, so that rows_update can keep it when a few contacts change, and the
  ! solve's sums are then those of a fresh build bit for bit (the trajectory does not
  ! depend on how the steps are split into calls).  Three passes: the rows below in
  ! the contacts' order; from them, in ascending order of their disks, the rows above
  ! (each ascending, since its entries arrive in that order); from those, likewise,
  ! the rows below again.
  pure subroutine contact_rows(n, nc, ci, cj, zeta, b, up, dn, ous, ou, ods, od, deg, dg)
    integer, intent(in) :: n, nc, ci(nc), cj(nc)
    real(real64), intent(in) :: zeta, b
    integer, intent(out) :: up(wl, n), dn(wl, n), ous(n + 1), ou(max(1, nc)), &
                            ods(n + 1), od(max(1, nc)), deg(n)
    real(real64), intent(out) :: dg(n)
    integer :: i, k, lo, hi, cu(n), cd(n)
    cu = 0
    cd = 0
    do k = 1, nc
      lo = min(ci(k), cj(k))
      hi = max(ci(k), cj(k))
      cu(lo) = cu(lo) + 1
      cd(hi) = cd(hi) + 1
    end do
    ous(1) = 1
    ods(1) = 1
    do i = 1, n
      deg(i) = cu(i) + cd(i)
      dg(i) = zeta + b * deg(i)
      ous(i + 1) = ous(i) + max(0, cu(i) - wl)
      ods(i + 1) = ods(i) + max(0, cd(i) - wl)
    end do
    up = n + 1
    dn = n + 1
    cd = 0
    do k = 1, nc
      lo = min(ci(k), cj(k))
      hi = max(ci(k), cj(k))
      cd(hi) = cd(hi) + 1
      call row_put(n, dn, ods, od, hi, cd(hi), lo)
    end do
    call rows_transpose(n, dn, ods, od, cd, up, ous, ou, cu)
    call rows_transpose(n, up, ous, ou, cu, dn, ods, od, cd)
  end subroutine contact_rows

  ! The rows t (tell, tos, to: the entries of each disk k in its own row) of the
  ! relation whose rows s hold, scnt(i) entries in row i: disk i appended to the row
  ! of each of its entries, disks i in ascending order, so that every row of t is
  ! ascending; tcnt(k) the entries of t's row k.
  pure subroutine rows_transpose(n, sell, sos, so, scnt, tell, tos, to, tcnt)
    integer, intent(in) :: n, sell(wl, n), sos(n + 1), so(*), scnt(n), tos(n + 1)
    integer, intent(inout) :: tell(wl, n), to(*)
    integer, intent(out) :: tcnt(n)
    integer :: i, q, k
    tcnt = 0
    do i = 1, n
      do q = 1, scnt(i)
        k = row_entry(n, sell, sos, so, i, q)
        tcnt(k) = tcnt(k) + 1
        call row_put(n, tell, tos, to, k, tcnt(k), i)
      end do
    end do
  end subroutine rows_transpose

  ! Entry q of row i (its slots, then its overflow o(os(i):)) set to e.
  pure subroutine row_put(n, ell, os, o, i, q, e)
    integer, intent(in) :: n, os(n + 1), i, q, e
    integer, intent(inout) :: ell(wl, n), o(*)
    if (q <= wl) then
      ell(q, i) = e
    else
      o(os(i) + q - wl - 1) = e
    end if
  end subroutine row_put

  ! Entry q of row i.
  pure integer function row_entry(n, ell, os, o, i, q)
    integer, intent(in) :: n, ell(wl, n), os(n + 1), o(*), i, q
    if (q <= wl) then
      row_entry = ell(q, i)
    else
      row_entry = o(os(i) + q - wl - 1)
    end if
  end function row_entry

  ! The rows, diagonal and degrees of contact_rows and rows_setup made those of the
  ! contacts flag, from those of the contacts of the same list before the pairs
  ! kc(1:nchg) changed (pyflow_forces compute_forces' flags), nc their number: each
  ! changed pair inserted into or removed from its two rows (row_edit), in place, in
  ! the rows' ascending order, so that the result is a fresh build's bit for bit.
  ! A rebuild of the rows was 340 us at N = 14,400, at 11% of the steps (about 4% of
  ! a step; docs/benchmarks.md); this is a few operations per changed pair.  ok =
  ! .false.: a row longer than row_edit takes, or a pair not where its flag says (not
  ! expected; the caller then builds the rows afresh, whatever was left here).
  pure subroutine rows_update(n, npmax, pi, pj, flag, nchg, kc, zeta, b, up, dn, ous, ou, &
                              ods, od, nc, deg, dg, di, sd, dgmax, ok)
    integer, intent(in) :: n, npmax, pi(npmax), pj(npmax), nchg, kc(nchg)
    logical(1), intent(in) :: flag(npmax)
    real(real64), intent(in) :: zeta, b
    integer, intent(inout) :: up(wl, n), dn(wl, n), ous(n + 1), ou(:), ods(n + 1), &
                              od(:), nc, deg(n)
    real(real64), intent(inout) :: dg(n), di(n), sd(n), dgmax
    logical, intent(out) :: ok
    integer :: c, c2, k, i, ri, rj, lo, hi, dd, off(sgs_stride)
    call sweep_rank_offsets(n, off)
    ok = .true.
    do c = 1, nchg
      k = kc(c)
      ri = sweep_position(pi(k), off)
      rj = sweep_position(pj(k), off)
      lo = min(ri, rj)
      hi = max(ri, rj)
      call row_edit(n, lo, hi, flag(k), up, ous, ou, ok)
      if (.not. ok) return
      call row_edit(n, hi, lo, flag(k), dn, ods, od, ok)
      if (.not. ok) return
      dd = merge(1, -1, flag(k))
      nc = nc + dd
      deg(lo) = deg(lo) + dd
      deg(hi) = deg(hi) + dd
      do c2 = 1, 2                          ! (both disks; the expressions of
        i = merge(lo, hi, c2 == 1)          ! contact_rows and rows_setup)
        dg(i) = zeta + b * deg(i)
        sd(i) = sqrt(dg(i))
        di(i) = 1.0_real64 / dg(i)
      end do
    end do
    dgmax = zeta + b * max(0, maxval(deg))   ! (as rows_setup: the same expression)
  end subroutine rows_update

  ! Disk e inserted into (add) or removed from row i of an ELL layout with overflow
  ! (ell, os, o as contact_rows' up, ous, ou or dn, ods, od), the row kept ascending,
  ! its first wl in the slots; the overflow of the disks after i moves by one where
  ! the row's own overflow grows or shrinks (rare: 1% of the disks have one).
  ! ok = .false. (nothing is changed): e already there (add) or not there (remove),
  ! a row of more than wl + row_max - 1 entries, or no room left in o.
  pure subroutine row_edit(n, i, e, add, ell, os, o, ok)
    integer, intent(in) :: n, i, e
    logical(1), intent(in) :: add
    integer, intent(inout) :: ell(wl, n), os(n + 1), o(:)
    logical, intent(out) :: ok
    integer, parameter :: row_max = 64
    integer :: t(wl + row_max), c, p, q, nov, d, used
    ok = .false.
    nov = os(i + 1) - os(i)
    if (nov >= row_max) return
    c = 0
    do q = 1, wl                          ! (the slots are filled from the first)
      if (ell(q, i) > n) exit
      c = c + 1
      t(c) = ell(q, i)
    end do
    do q = os(i), os(i + 1) - 1
      c = c + 1
      t(c) = o(q)
    end do
    p = c + 1                             ! the first entry not below e
    do q = 1, c
      if (t(q) >= e) then
        p = q
        exit
      end if
    end do
    if (add) then
      if (p <= c) then
        if (t(p) == e) return
      end if
      do q = c, p, -1
        t(q + 1) = t(q)
      end do
      t(p) = e
      c = c + 1
    else
      if (p > c) return
      if (t(p) /= e) return
      do q = p, c - 1
        t(q) = t(q + 1)
      end do
      c = c - 1
    end if
    d = max(0, c - wl) - nov
    used = os(n + 1) - 1
    if (d > 0) then
      if (used + d > size(o)) return
      do q = used, os(i + 1), -1
        o(q + d) = o(q)
      end do
    else if (d < 0) then
      do q = os(i + 1), used
        o(q + d) = o(q)
      end do
    end if
    if (d /= 0) os(i + 1:n + 1) = os(i + 1:n + 1) + d
    ell(:, i) = n + 1
    do q = 1, min(c, wl)
      ell(q, i) = t(q)
    end do
    do q = wl + 1, c
      o(os(i) + q - wl - 1) = t(q)
    end do
    ok = .true.
  end subroutine row_edit

  ! t = (D + E^T)^(-1) (sd u): the backward sweep, disks n down to 1, each gathering
  ! its contacts k > i, final when it is reached.  t(:, n + 1) is the padding's zero.
  ! u is first set to z + beta u at each disk (the conjugate-gradient direction,
  ! fused; with beta = 0 to z, whatever u held).
  pure subroutine sweep_back(n, m, up, ous, ou, b, di, sd, z, beta, u, t)
    integer, intent(in) :: n, m, up(wl, n), ous(n + 1), ou(m)
    real(real64), intent(in) :: b, di(n), sd(n), z(2, n), beta
    real(real64), intent(inout) :: u(2, n)
    real(real64), intent(out) :: t(2, n + 1)
    integer :: i, k, k1, k2, k3, k4, k5
    real(real64) :: s1, s2, u1, u2
    ! (the two components as scalars: array sections of length 2 compiled to loops
    ! and shuffles, twice the time)
    t(:, n + 1) = 0.0_real64
    do i = n, 1, -1
      if (beta /= 0.0_real64) then
        u1 = z(1, i) + beta * u(1, i)
        u2 = z(2, i) + beta * u(2, i)
      else                     ! the first direction: z itself
        u1 = z(1, i)
        u2 = z(2, i)
      end if
      u(1, i) = u1
      u(2, i) = u2
      k1 = up(1, i)
      k2 = up(2, i)
      k3 = up(3, i)
      k4 = up(4, i)
      k5 = up(5, i)
      s1 = ((t(1, k1) + t(1, k2)) + (t(1, k3) + t(1, k4))) + t(1, k5)
      s2 = ((t(2, k1) + t(2, k2)) + (t(2, k3) + t(2, k4))) + t(2, k5)
      do k = ous(i), ous(i + 1) - 1
        s1 = s1 + t(1, ou(k))
        s2 = s2 + t(2, ou(k))
      end do
      t(1, i) = (sd(i) * u1 + b * s1) * di(i)
      t(2, i) = (sd(i) * u2 + b * s2) * di(i)
    end do
  end subroutine sweep_back

  ! The forward sweep yw = (D + E)^(-1) w, disks 1 to n, each gathering its contacts
  ! k < i (yw(:, n + 1) the padding's zero), for w = sd p - dg t: Eisenstat's
  ! product y = sd (t + yw), with p . y in pq.
  pure subroutine sweep_fwd(n, m, dn, ods, od, b, dg, di, sd, p, t, yw, y, pq)
    integer, intent(in) :: n, m, dn(wl, n), ods(n + 1), od(m)
    real(real64), intent(in) :: b, dg(n), di(n), sd(n), p(2, n), t(2, n + 1)
    real(real64), intent(out) :: yw(2, n + 1), y(2, n), pq
    integer :: i, k, k1, k2, k3, k4, k5
    real(real64) :: w1, w2, s1, s2, a1, a2, y1, y2
    yw(:, n + 1) = 0.0_real64
    a1 = 0.0_real64
    a2 = 0.0_real64
    do i = 1, n
      w1 = sd(i) * p(1, i) - dg(i) * t(1, i)
      w2 = sd(i) * p(2, i) - dg(i) * t(2, i)
      k1 = dn(1, i)
      k2 = dn(2, i)
      k3 = dn(3, i)
      k4 = dn(4, i)
      k5 = dn(5, i)
      s1 = ((yw(1, k1) + yw(1, k2)) + (yw(1, k3) + yw(1, k4))) + yw(1, k5)
      s2 = ((yw(2, k1) + yw(2, k2)) + (yw(2, k3) + yw(2, k4))) + yw(2, k5)
      do k = ods(i), ods(i + 1) - 1
        s1 = s1 + yw(1, od(k))
        s2 = s2 + yw(2, od(k))
      end do
      y1 = (w1 + b * s1) * di(i)
      y2 = (w2 + b * s2) * di(i)
      yw(1, i) = y1
      yw(2, i) = y2
      y1 = sd(i) * (t(1, i) + y1)
      y2 = sd(i) * (t(2, i) + y2)
      a1 = a1 + p(1, i) * y1
      a2 = a2 + p(2, i) * y2
      y(1, i) = y1
      y(2, i) = y2
    end do
    pq = a1 + a2
  end subroutine sweep_fwd

  ! s = || C rh ||^2 with C = (D + E) D^(-1/2): the residual f - A v of the original
  ! system whose transformed residual is rh (rh = C^(-1) r).  zw is work space: zw(:, i)
  ! = D^(-1/2) rh(:, i) is written when disk i is reached, after its own gather of the
  ! disks k < i (already written: one pass).
  pure subroutine true_res2(n, m, dn, ods, od, b, di, sd, rh, zw, s)
    integer, intent(in) :: n, m, dn(wl, n), ods(n + 1), od(m)
    real(real64), intent(in) :: b, di(n), sd(n), rh(2, n)
    real(real64), intent(out) :: zw(2, n + 1), s
    real(real64) :: o1, o2, g1, g2, a1, a2, w
    integer :: i, k, k1, k2, k3, k4, k5
    zw(:, n + 1) = 0.0_real64
    a1 = 0.0_real64
    a2 = 0.0_real64
    do i = 1, n                ! (components as scalars: see sweep_back)
      k1 = dn(1, i)
      k2 = dn(2, i)
      k3 = dn(3, i)
      k4 = dn(4, i)
      k5 = dn(5, i)
      g1 = ((zw(1, k1) + zw(1, k2)) + (zw(1, k3) + zw(1, k4))) + zw(1, k5)
      g2 = ((zw(2, k1) + zw(2, k2)) + (zw(2, k3) + zw(2, k4))) + zw(2, k5)
      do k = ods(i), ods(i + 1) - 1
        g1 = g1 + zw(1, od(k))
        g2 = g2 + zw(2, od(k))
      end do
      o1 = sd(i) * rh(1, i) - b * g1
      o2 = sd(i) * rh(2, i) - b * g2
      a1 = a1 + o1 * o1
      a2 = a2 + o2 * o2
      w = sd(i) * di(i)                   ! 1 / sd without a division
      zw(1, i) = rh(1, i) * w
      zw(2, i) = rh(2, i) * w
    end do
    s = a1 + a2
  end subroutine true_res2

  ! One conjugate-gradient update, x += al p, r -= al q, returning r . r from the same
  ! pass, in four interleaved partial sums (a single running sum is one long chain of
  ! dependent additions; the order is fixed, so the result is reproducible bit for bit;
  ! p: the direction in x's variables).
  pure subroutine update(n, al, p, q, x, r, rr)
    integer, intent(in) :: n
    real(real64), intent(in) :: al, p(2 * n), q(2 * n)
    real(real64), intent(inout) :: x(2 * n), r(2 * n)
    real(real64), intent(out) :: rr
    real(real64) :: a1, a2, a3, a4, r1, r2, r3, r4
    integer :: i, m, m4
    a1 = 0.0_real64; a2 = 0.0_real64; a3 = 0.0_real64; a4 = 0.0_real64
    m = 2 * n                  ! flat over both components, four partial sums
    m4 = m - mod(m, 4)
    do i = 1, m4, 4
      x(i) = x(i) + al * p(i)
      x(i + 1) = x(i + 1) + al * p(i + 1)
      x(i + 2) = x(i + 2) + al * p(i + 2)
      x(i + 3) = x(i + 3) + al * p(i + 3)
      r1 = r(i) - al * q(i)
      r2 = r(i + 1) - al * q(i + 1)
      r3 = r(i + 2) - al * q(i + 2)
      r4 = r(i + 3) - al * q(i + 3)
      r(i) = r1
      r(i + 1) = r2
      r(i + 2) = r3
      r(i + 3) = r4
      a1 = a1 + r1 * r1
      a2 = a2 + r2 * r2
      a3 = a3 + r3 * r3
      a4 = a4 + r4 * r4
    end do
    do i = m4 + 1, m
      x(i) = x(i) + al * p(i)
      r(i) = r(i) - al * q(i)
      a1 = a1 + r(i) * r(i)
    end do
    rr = (a1 + a2) + (a3 + a4)
  end subroutine update

  ! Solve (zeta I + b L) v = f by conjugate gradients preconditioned with symmetric
  ! Gauss-Seidel, M = (D + E) D^(-1) (D + E^T) (contact_rows), from the guess in x,
  ! until ||f - A v|| <= tol ||f|| (2-norm over all 2n components).
  ! f(2, n): the forces in the disks' order, components side by side (as the forces'
  ! sum fw holds them: run_steps' Euler step passes it, no copy), replaced by zeta v (the force the
  ! frictionless update would need for the same move) when the solve succeeds; x:
  ! the guess and then the solution v, in the sweeps' order (disk perm(i) in column
  ! i; the caller keeps its history so, and column n + 1 is the padding's zero).
  ! The iteration runs on the correction v - v0 in Eisenstat's form: CG on
  ! C^(-1) A C^(-T), C = (D + E) D^(-1/2), whose product is one backward and one
  ! forward sweep (the backward one gives the direction C^(-T) p in the original
  ! variables, so v itself is updated) (together one pass over the contacts, as one product with A), so a
  ! preconditioned iteration costs what a Jacobi one did, and takes about half as many
  ! (measured: docs/benchmarks.md).  Its residual rh = C^(-1) r; the stop is on the
  ! original residual r = C rh (true_res2), evaluated when ||rh|| times the last
  ! measured ratio ||r|| / ||rh|| says it may be reached.  The recurrence drifts from
  ! the true residual by about iters eps kappa ||f|| (kappa <= 1 + 2 b deg_max /
  ! zeta); where that could reach a tenth of the target, the true residual f - A v is
  ! recomputed and the iteration restarted from it, so the stop is on the true residual
  ! to 10%.  iters: preconditioned products of the iteration (the checks excluded).
  ! res: the relative residual ||f - A v|| / ||f|| of the returned v, as the stop
  ! measured it (to the recurrence's drift).  status st_cg: not converged within
  ! maxit iterations (x is the last iterate, its residual's sum removed as below; f is
  ! left as it was; the caller does not take the step).  A non-finite f is passed through (v = f / diag) for the caller's
  ! non-finite check to name the particle.
  subroutine solve_rows(n, nc, zeta, b, up, dn, ous, ou, ods, od, dg, di, sd, dgmax, &
                        perm, f, x, tol, maxit, iters, res, status)
    integer, intent(in) :: n, nc, maxit
    integer, intent(in) :: up(wl, n), dn(wl, n), ous(n + 1), ou(max(1, nc)), &
                           ods(n + 1), od(max(1, nc)), perm(n)
    real(real64), intent(in) :: zeta, b, dg(n), di(n), sd(n), dgmax, tol
    real(real64), intent(inout) :: f(2, n), x(2, n + 1)
    integer, intent(out) :: iters, status
    real(real64), intent(out) :: res
    integer :: i, j0, c, jq, off(sgs_stride)
    real(real64) :: fn2, target2, rr, rrh, rrn, pq, al, beta, kappa, ratio, sv(2)
    real(real64) :: a1, a2, a3, a4, g1, g2, g3, g4
    logical :: verified
    ! (2, n): rhs, transformed residual, direction, product, the direction in the
    ! original variables (sweep_back's t = C^(-T) p), sweeps' work (the solve's own: a
    ! work space kept by the caller across solves made a step 3% slower in paired
    ! timings, two rounds running, docs/benchmarks.md)
    real(real64), allocatable :: fb(:, :), rh(:, :), p(:, :), q(:, :), t(:, :), yw(:, :)
    status = st_ok
    iters = 0
    res = 0.0_real64
    allocate (fb(2, n), rh(2, n), p(2, n), q(2, n), t(2, n + 1), yw(2, n + 1))
    kappa = 1.0_real64 + 2.0_real64 * (dgmax - zeta) / zeta
    ! into the sweeps' order, with ||f||^2 from the same pass (in four partial sums: a
    ! single running sum is one long chain of dependent additions; the order is fixed)
    a1 = 0.0_real64; a2 = 0.0_real64; a3 = 0.0_real64; a4 = 0.0_real64
    do i = 1, n - 1, 2
      g1 = f(1, perm(i))
      g2 = f(2, perm(i))
      g3 = f(1, perm(i + 1))
      g4 = f(2, perm(i + 1))
      fb(1, i) = g1
      fb(2, i) = g2
      fb(1, i + 1) = g3
      fb(2, i + 1) = g4
      a1 = a1 + g1 * g1
      a2 = a2 + g2 * g2
      a3 = a3 + g3 * g3
      a4 = a4 + g4 * g4
    end do
    if (mod(n, 2) == 1) then
      g1 = f(1, perm(n))
      g2 = f(2, perm(n))
      fb(1, n) = g1
      fb(2, n) = g2
      a1 = a1 + g1 * g1
      a2 = a2 + g2 * g2
    end if
    fn2 = (a1 + a2) + (a3 + a4)
    x(:, n + 1) = 0.0_real64                    ! (the padding's zero, whatever the caller's)
    if (.not. (fn2 <= huge(1.0_real64))) then
      do i = 1, n
        x(1, i) = fb(1, i) * di(i)
        x(2, i) = fb(2, i) * di(i)
        f(1, perm(i)) = zeta * x(1, i)
        f(2, perm(i)) = zeta * x(2, i)
      end do
      res = fn2                                 ! (non-finite as f)
      return
    end if
    if (fn2 == 0.0_real64) then                        ! (f zero, or so small that its
      x = 0.0_real64                                   ! squares underflow: v = 0, and
      f = 0.0_real64                                   ! zeta v = 0 as before)
      return
    end if
    target2 = tol * tol * fn2
    verified = .false.
    outer: do                                   ! restarts on the true residual
      if (verified) exit outer
      call residual_fwd(n, nc, up, dn, ous, ou, ods, od, b, dg, di, sd, fb, x, yw, rh, &
                        rr, rrh)
      if (rr <= target2) exit outer
      if (iters >= maxit) then
        status = st_cg
        exit outer
      end if
      ratio = rr / rrh
      beta = 0.0_real64
      do while (iters < maxit)
        call sweep_back(n, nc, up, ous, ou, b, di, sd, rh, beta, p, t)
        call sweep_fwd(n, nc, dn, ods, od, b, dg, di, sd, p, t, yw, q, pq)
        iters = iters + 1
        al = rrh / pq
        call update(n, al, t, q, x, rh, rrn)      ! t = C^(-T) p: x moves by al t
        if (rrn * ratio <= target2) then        ! may be there: measure r = C rh
          call true_res2(n, nc, dn, ods, od, b, di, sd, rh, yw, rr)
          ratio = rr / rrn
          if (rr <= target2) then
            verified = iters * epsilon(1.0_real64) * kappa < 0.1_real64 * tol
            exit
          end if
        end if
        beta = rrn / rrh
        rrh = rrn
      end do
    end do outer
    ! The friction is internal: 1^T A = zeta 1^T (L's columns sum to zero), so the
    ! residual's sum is sum f - zeta sum v exactly, and adding its share to every disk
    ! removes it (A 1 = zeta 1) without raising ||r||: zeta sum v = sum f to rounding,
    ! whatever the tolerance (the centre of mass moves as the forces say).
    call residual_sum(n, zeta, fb, x, sv)
    sv = sv / (n * zeta)
    ! rr: ||r||^2 the stop was decided on (to the drift); the sum's removal takes
    ! n |zeta sv|^2 from it (r - mean r is orthogonal to the mean)
    res = sqrt(max(0.0_real64, rr - n * zeta**2 * (sv(1)**2 + sv(2)**2)) / fn2)
    if (status /= st_ok) then
      do i = 1, n
        x(1, i) = x(1, i) + sv(1)
        x(2, i) = x(2, i) + sv(2)
      end do
      return
    end if
    ! back into the disks' order, disk by disk, the sum removed in the same pass: a
    ! gather from x (a scatter into f, two stores per disk to distant lines, was 4% of
    ! a step at N = 14,400; docs/benchmarks.md); disk j = j0 + c of a run of
    ! sgs_stride sits at off(c) + j0 / sgs_stride + 1 (sweep_position, without its
    ! division and remainder per disk)
    call sweep_rank_offsets(n, off)
    do j0 = 0, n - 1, sgs_stride
      jq = j0 / sgs_stride + 1
      do c = 1, min(sgs_stride, n - j0)
        i = off(c) + jq
        g1 = x(1, i) + sv(1)
        g2 = x(2, i) + sv(2)
        x(1, i) = g1
        x(2, i) = g2
        f(1, j0 + c) = zeta * g1
        f(2, j0 + c) = zeta * g2
      end do
    end do
  end subroutine solve_rows

  ! s = sum_i (f(:, i) - zeta x(:, i)) per component, in two interleaved partial sums
  ! per component (one running sum is a chain of dependent additions); the order is
  ! fixed, so the result is reproducible bit for bit.
  pure subroutine residual_sum(n, zeta, f, x, s)
    integer, intent(in) :: n
    real(real64), intent(in) :: zeta, f(2, n), x(2, n + 1)
    real(real64), intent(out) :: s(2)
    real(real64) :: a1, a2, c1, c2
    integer :: i
    a1 = 0.0_real64; a2 = 0.0_real64; c1 = 0.0_real64; c2 = 0.0_real64
    do i = 1, n - 1, 2
      a1 = a1 + (f(1, i) - zeta * x(1, i))
      a2 = a2 + (f(2, i) - zeta * x(2, i))
      c1 = c1 + (f(1, i + 1) - zeta * x(1, i + 1))
      c2 = c2 + (f(2, i + 1) - zeta * x(2, i + 1))
    end do
    if (mod(n, 2) == 1) then
      a1 = a1 + (f(1, n) - zeta * x(1, n))
      a2 = a2 + (f(2, n) - zeta * x(2, n))
    end if
    s(1) = a1 + c1
    s(2) = a2 + c2
  end subroutine residual_sum


  ! The contact rows and the diagonal, its inverse and square root, for solve_rows:
  ! a function of the contact graph alone (b and zeta constant), so a caller may keep
  ! them while the contacts do not change.  The rows are in the sweeps' order
  ! (sweep_order: disks taken with a stride of sgs_stride in index order, a function of
  ! n alone, which the caller's perm and history follow).
  ! Contacts join disks of nearby index (the list is built cell by cell; median index
  ! gap 4 at N = 900), and a sweep in index order waits at every disk for the one just
  ! computed; strided, a disk's contacts were computed long before (the order leaves
  ! the iterations as they were: 2.71 against 2.74 per step, measured in numpy).
  ! deg: each disk's number of contacts, by its position in the sweeps' order, as dg
  ! (for rows_update).
  pure subroutine rows_setup(n, nc, ci, cj, zeta, b, up, dn, ous, ou, ods, od, deg, dg, di, &
                             sd, dgmax)
    integer, intent(in) :: n, nc, ci(nc), cj(nc)
    real(real64), intent(in) :: zeta, b
    integer, intent(out) :: up(wl, n), dn(wl, n), ous(n + 1), ou(max(1, nc)), &
                            ods(n + 1), od(max(1, nc)), deg(n)
    real(real64), intent(out) :: dg(n), di(n), sd(n), dgmax
    integer :: i, k, ri(nc), rj(nc), off(sgs_stride)
    call sweep_rank_offsets(n, off)
    do k = 1, nc
      ri(k) = sweep_position(ci(k), off)
      rj(k) = sweep_position(cj(k), off)
    end do
    call contact_rows(n, nc, ri, rj, zeta, b, up, dn, ous, ou, ods, od, deg, dg)
    do i = 1, n
      sd(i) = sqrt(dg(i))
      di(i) = 1.0_real64 / dg(i)
    end do
    dgmax = zeta + b * max(0, maxval(deg))   ! (the largest dg: it grows with deg)
  end subroutine rows_setup

  ! solve_rows with its rows set up here (one solve), v in the disks' order.
  subroutine solve_velocities(n, nc, ci, cj, zeta, b, f, v, tol, maxit, iters, res, status)
    integer, intent(in) :: n, nc, ci(nc), cj(nc), maxit
    real(real64), intent(in) :: zeta, b, f(n, 2), tol
    real(real64), intent(inout) :: v(n, 2)
    integer, intent(out) :: iters, status
    real(real64), intent(out) :: res
    real(real64), allocatable :: dg(:), di(:), sd(:), fw(:, :), x(:, :)
    integer, allocatable :: up(:, :), dn(:, :), ous(:), ou(:), ods(:), od(:), deg(:)
    integer, allocatable :: perm(:)
    real(real64) :: dgmax
    integer :: i
    allocate (dg(n), di(n), sd(n), up(wl, n), dn(wl, n), ous(n + 1), ods(n + 1), &
              ou(max(1, nc)), od(max(1, nc)), deg(n), perm(n), fw(2, n), x(2, n + 1))
    call rows_setup(n, nc, ci, cj, zeta, b, up, dn, ous, ou, ods, od, deg, dg, di, sd, &
                    dgmax)
    call sweep_order(n, perm)
    fw = transpose(f)
    do i = 1, n
      x(1, i) = v(perm(i), 1)
      x(2, i) = v(perm(i), 2)
    end do
    call solve_rows(n, nc, zeta, b, up, dn, ous, ou, ods, od, dg, di, sd, dgmax, perm, fw, &
                    x, tol, maxit, iters, res, status)
    do i = 1, n
      v(perm(i), 1) = x(1, i)
      v(perm(i), 2) = x(2, i)
    end do
  end subroutine solve_velocities

  ! The solve's start: the extrapolation to the next step start of the h (0 to 3)
  ! levels of velocities in hist (newest first, one step apart): quadratic from three,
  ! linear from two, the last from one, zero from none.  Quadratic is O(dt^3) from the
  ! solution (measured 2.5e-8 relative at phi = 1.2, f_ext = 1e-3, b = zeta, against
  ! 1e-6 for linear and 3e-4 for the last velocities alone).  Other starts measured
  ! (python -m pyflow.studies.friction_starts, docs/benchmarks.md): a cubic takes more
  ! iterations (its weights amplify the levels' own errors, each a solution to cg_tol);
  ! the quadratic limited per disk where the history jumps takes 12% fewer at
  ! N = 14,400, but its loop of selects, which gfortran does not vectorize, costs more
  ! than that saves at N = 900.  The weights are extrapolate_levels' (the one
  ! definition): run_steps calls it on its history in the sweeps' order,
  ! Simulation.velocities calls extrapolate.
  subroutine extrapolate(n, hist, h, sol)
    integer, intent(in) :: n, h
    real(real64), intent(in) :: hist(n, 2, 3)
    real(real64), intent(out) :: sol(n, 2)
!f2py integer intent(hide), depend(hist) :: n = shape(hist, 0)
    call extrapolate_levels(2 * n, hist(:, :, 1), hist(:, :, 2), hist(:, :, 3), h, sol)
  end subroutine extrapolate

  ! extrapolate's weights on levels h1, h2, h3 (newest first) of m values each, in any
  ! layout (run_steps keeps its history in the sweeps' order): the one definition of
  ! the start (extrapolate, run_steps, level_shift).
  pure subroutine extrapolate_levels(m, h1, h2, h3, h, sol)
    integer, intent(in) :: m, h
    real(real64), intent(in) :: h1(m), h2(m), h3(m)
    real(real64), intent(out) :: sol(m)
    select case (h)
    case (3:)
      sol = 3.0_real64 * (h1 - h2) + h3
    case (2)
      sol = 2.0_real64 * h1 - h2
    case (1)
      sol = h1
    case default
      sol = 0.0_real64
    end select
  end subroutine extrapolate_levels

  ! The history made consistent with a change of the contacts (run_steps, when a step
  ! is taken; h1, h2, h3 the levels before it, h of them valid, sol the step's
  ! solution, whose start was extrapolate_levels' of the levels; w: work, m values).
  ! A contact that forms or breaks switches b on or off at once: the velocities jump
  ! by err = sol - start near it, and the quadratic through levels on both sides of
  ! the jump would carry it into the next two starts with weights 2 and -1.
  !   kind 1 (the contacts changed at this step): the older levels h1, h2 move by err,
  !     so that the history is the old curve moved onto the new solution;
  !   kind 2 (they changed at the step before): the oldest level that stays, h2, moves
  !     by -err, the slope the moved old curve lacked (err is, to first order, the
  !     change of slope at the jump).
  ! The next starts then miss only what the history cannot know (measured: docs/
  ! benchmarks.md).
  pure subroutine level_shift(m, kind, h, h1, h2, h3, sol, w)
    integer, intent(in) :: m, kind, h
    real(real64), intent(inout) :: h1(m), h2(m)
    real(real64), intent(in) :: h3(m), sol(m)
    real(real64), intent(out) :: w(m)
    call extrapolate_levels(m, h1, h2, h3, h, w)
    w = sol - w
    if (kind == 1) then
      h1 = h1 + w
      if (h >= 2) h2 = h2 + w
    else
      h2 = h2 - w
    end if
  end subroutine level_shift

  ! off(k): the positions before the k-th class of the sweeps' order (disks k,
  ! k + sgs_stride, ...), for sweep_position: sweep_order's inverse without an array.
  pure subroutine sweep_rank_offsets(n, off)
    integer, intent(in) :: n
    integer, intent(out) :: off(sgs_stride)
    integer :: k
    off(1) = 0
    do k = 2, sgs_stride
      off(k) = off(k - 1) + max(0, (n - (k - 1) + sgs_stride) / sgs_stride)
    end do
  end subroutine sweep_rank_offsets

  ! The position of disk j in the sweeps' order (perm(sweep_position(j)) = j).
  pure integer function sweep_position(j, off)
    integer, intent(in) :: j, off(sgs_stride)
    sweep_position = off(mod(j - 1, sgs_stride) + 1) + (j - 1) / sgs_stride + 1
  end function sweep_position

  ! The sweeps' order and each disk's position in it, as the solve computes them (for
  ! the tests: perm(rank(j)) = j).
  subroutine sweep_order_ranks(n, perm, rank)
    integer, intent(in) :: n
    integer(int32), intent(out) :: perm(n), rank(n)
    integer :: j, off(sgs_stride)
    call sweep_order(n, perm)
    call sweep_rank_offsets(n, off)
    do j = 1, n
      rank(j) = sweep_position(j, off)
    end do
  end subroutine sweep_order_ranks

  ! The sweeps' order: perm(r) the disk at position r, disks taken with a stride of
  ! sgs_stride in index order (rows_setup says why); a function of n alone.
  pure subroutine sweep_order(n, perm)
    integer, intent(in) :: n
    integer, intent(out) :: perm(n)
    integer :: i, k, r
    r = 0
    do k = 1, sgs_stride
      do i = k, n, sgs_stride
        r = r + 1
        perm(r) = i
      end do
    end do
  end subroutine sweep_order

  ! The rows run_steps would hold after the contacts of a list (pairs pi, pj, disks 1
  ! to n) went through the sets flags(:, 1), ..., flags(:, m), one step each (for the
  ! tests): rows_setup's of the first, then rows_update to each next.  ok = .false.:
  ! rows_update refused at least once (the rows of that set were then built afresh,
  ! as run_steps does).  ou, od hold ous(n + 1) - 1 and ods(n + 1) - 1 entries.
  ! slots: the caller's idea of wl (f2py cannot size an array by a module parameter);
  ! another value returns nc = -1 and nothing else.
  subroutine rows_of_contacts(n, npmax, m, pi, pj, flags, zeta, b, slots, up, dn, ous, &
                              ou, ods, od, deg, dg, di, sd, dgmax, nc, ok)
    integer, intent(in) :: n, npmax, m, slots
    integer(int32), intent(in) :: pi(npmax), pj(npmax)
    logical(1), intent(in) :: flags(npmax, m)
    real(real64), intent(in) :: zeta, b
    integer(int32), intent(out) :: up(slots, n), dn(slots, n), ous(n + 1), ou(npmax), &
                                   ods(n + 1), od(npmax), deg(n)
    integer, intent(out) :: nc
    real(real64), intent(out) :: dg(n), di(n), sd(n), dgmax
    logical, intent(out) :: ok
!f2py integer intent(hide), depend(pi) :: npmax = len(pi)
!f2py integer intent(hide), depend(flags) :: m = shape(flags, 1)
    integer :: ci(npmax), cj(npmax), kc(npmax), nchg, k, s
    logical :: done
    nc = -1
    ok = .false.
    if (slots /= wl .or. m < 1) return
    ok = .true.
    ou = 0
    od = 0
    call contacts_from_flags(npmax, npmax, pi, pj, flags(:, 1), ci, cj, nc)
    call rows_setup(n, nc, ci(1:nc), cj(1:nc), zeta, b, up, dn, ous, ou, ods, od, deg, &
                    dg, di, sd, dgmax)
    do s = 2, m
      nchg = 0
      do k = 1, npmax
        if (flags(k, s) .neqv. flags(k, s - 1)) then
          nchg = nchg + 1
          kc(nchg) = k
        end if
      end do
      call rows_update(n, npmax, pi, pj, flags(:, s), nchg, kc(1:nchg), zeta, b, up, dn, &
                       ous, ou, ods, od, nc, deg, dg, di, sd, dgmax, done)
      if (.not. done) then
        ok = .false.
        call contacts_from_flags(npmax, npmax, pi, pj, flags(:, s), ci, cj, nc)
        call rows_setup(n, nc, ci(1:nc), cj(1:nc), zeta, b, up, dn, ous, ou, ods, od, &
                        deg, dg, di, sd, dgmax)
      end if
    end do
  end subroutine rows_of_contacts

  ! The velocities of the friction model at the state x for the forces f (Python's
  ! Simulation.velocities and the tests): contacts from the list, then the solve from
  ! the given v, with zeta, b, cg_tol of prm and cg_maxit of sw (pyflow_layout).  res
  ! and status as solve_rows'; status 12: prm or sw of the wrong size (nothing done).
  subroutine friction_velocities(n, x, npmax, npairs, pi, pj, shx, shy, ivs, prm, sw, f, &
                                 v, iters, res, status)
    integer, intent(in) :: n, npmax, npairs
    real(real64), intent(in) :: x(n, 2), shx(npmax), shy(npmax), ivs(npmax)
    real(real64), intent(in) :: prm(:)
    integer(int32), intent(in) :: sw(:)
    integer(int32), intent(in) :: pi(npmax), pj(npmax)
    real(real64), intent(in) :: f(n, 2)
    real(real64), intent(inout) :: v(n, 2)
    integer, intent(out) :: iters, status
    real(real64), intent(out) :: res
!f2py integer intent(hide), depend(x) :: n = shape(x, 0)
!f2py integer intent(hide), depend(pi) :: npmax = len(pi)
    integer, allocatable :: ci(:), cj(:)
    integer :: nc
    iters = 0
    res = 0.0_real64
    if (size(prm) /= nprm .or. size(sw) /= nsw) then
      status = st_layout
      return
    end if
    allocate (ci(npmax), cj(npmax))
    call contact_graph(n, x, npmax, npairs, pi, pj, shx, shy, ivs, ci, cj, nc)
    call solve_velocities(n, nc, ci(1:nc), cj(1:nc), prm(p_zeta), prm(p_b), f, v, &
                          prm(p_cg_tol), sw(w_cg_maxit), iters, res, status)
  end subroutine friction_velocities

end module pyflow_friction
