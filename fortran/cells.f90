! Linked-cell binning of the channel and the Verlet half list built from it.
!
! Geometry (paper, "Simulation methods"): periodic in x with period lx, walls in y
! (no wrapping in y).  A pair (i, j) enters the list when its distance is
! below s_ij + skin, s_ij = (sigma_i + sigma_j)/2 (the paper's sigma_ij).  With the
! rebuild rule of integrate.f90 (largest displacement since the build > skin/2) no
! pair can come into contact (r < s_ij) before the next build.
!
! The list is flat, ordered by i: pair k is (pi(k), pj(k)), with the x
! offset shx(k) that turns x_i - x_j into the minimum-image separation for the
! positions the list was built from, and ivs(k) = 1/s_ij (so the force loop needs
! no division by s_ij and no gather of the diameters).  No state is kept between
! calls.
module pyflow_cells
  use, intrinsic :: iso_fortran_env, only: real64, int32
  use pyflow_layout, only: st_ok, st_capacity, st_nonfinite, st_box, st_layout, st_range, &
    wrap_log2, nprm, p_lx, p_ly, p_w, p_sigma_obs, p_skin, nsw, w_walls, w_obstacle, &
    w_pery, w_pairy, nest, e_skin
  implicit none
  private
  public :: wrap_x, build_list, boundary_list, skin_in_force, y_images, list_reach

contains

  ! Wrap x into [0, lx) (and y into [0, ly) when sw(w_pery) /= 0; lx, ly from prm),
  ! counting the periods crossed in img (unwrapped x = x + img(:,1) lx, y = y +
  ! img(:,2) ly).
  ! status: 0 ok; 2 a non-finite coordinate (bad = particle); 13 a coordinate
  ! 2^wrap_log2 periods or more from the box (its period count would overflow).  Both
  ! are checked before any floor(), undefined there; nothing is changed then.  12:
  ! prm or sw of the wrong size (nothing done).
  subroutine wrap_x(n, x, img, prm, sw, status, bad)
    integer, intent(in) :: n
    real(real64), intent(inout) :: x(n, 2)
    integer(int32), intent(inout) :: img(n, 2)
    real(real64), intent(in) :: prm(:)
    integer(int32), intent(in) :: sw(:)
    integer, intent(out) :: status, bad
!f2py integer intent(hide), depend(x) :: n = shape(x, 0)
    integer :: i, a, na
    real(real64) :: lx, ly, per(2)
    bad = 0
    status = st_layout
    if (size(prm) /= nprm .or. size(sw) /= nsw) return
    lx = prm(p_lx)
    ly = prm(p_ly)
    per = [lx, ly]
    na = merge(2, 1, sw(w_pery) /= 0)
    call check_range(n, x, lx, ly, status, bad)
    if (status /= st_ok) return
    do a = 1, na
      do i = 1, n
        call wrap1(x(i, a), img(i, a), per(a))
      end do
    end do
  end subroutine wrap_x

  ! status 2 (non-finite) or 13 (beyond 2^wrap_log2 periods, lx in x, ly in y) for
  ! the first such particle bad; 0 if every coordinate is fine
  pure subroutine check_range(n, x, lx, ly, status, bad)
    integer, intent(in) :: n
    real(real64), intent(in) :: x(n, 2), lx, ly
    integer, intent(out) :: status, bad
    integer :: i, a
    real(real64) :: lim(2)
    lim = 2.0_real64**wrap_log2 * [lx, ly]
    status = st_ok
    bad = 0
    do i = 1, n
      do a = 1, 2
        if (.not. (abs(x(i, a)) <= huge(1.0_real64))) then
          status = st_nonfinite
        else if (.not. (abs(x(i, a)) < lim(a))) then
          status = st_range
        end if
        if (status /= st_ok) then
          bad = i
          return
        end if
      end do
    end do
  end subroutine check_range

  pure subroutine wrap1(v, k, per)
    real(real64), intent(inout) :: v
    integer, intent(inout) :: k
    real(real64), intent(in) :: per
    integer :: m
    if (v >= 0.0_real64 .and. v < per) return
    m = floor(v / per)
    v = v - m * per
    ! floor/multiply can land on the boundary by rounding: fix it exactly
    if (v >= per) then
      v = v - per
      m = m + 1
    end if
    if (v < 0.0_real64) then
      v = v + per
      m = m - 1
    end if
    k = k + m
  end subroutine wrap1

  ! Build the half list from positions xb (x already in [0, lx)), with the skin in
  ! force (skin_in_force), periodic in y where the list holds the y images (y_images).
  ! Particles are counting-sorted by cell so each cell's members are contiguous; each
  ! particle i then scans the members after it in its own cell and all members of the
  ! four forward cells (0,+1), (+1,-1), (+1,0), (+1,+1): every pair image is met once.
  ! Pairs come out grouped by i in ascending order (pj may be smaller than pi).
  ! Forward in x matches the column-wise labels of the initial state (geometry.py):
  ! most partners then have j > i, which measured 25% faster in the force kernel.
  ! status (pyflow_layout): 0 ok; 1 list capacity maxpairs too small (npairs returns
  ! the size needed, nothing is truncated silently); 2 non-finite position (bad =
  ! particle); 3 box too short in x for the minimum image (lx < 2 (sigma_max + skin));
  ! 13 a coordinate too far from the box for the cell index (as wrap_x); 12 prm, sw or
  ! est of the wrong size (nothing done).
  ! (Over 60 lines: the counting sort's arrays feed the scan directly; split, the two
  ! halves would share ten arrays through their argument lists.)
  subroutine build_list(n, xb, d, prm, sw, est, maxpairs, pi, pj, shx, shy, ivs, npairs, &
                        status, bad)
    integer, intent(in) :: n, maxpairs
    real(real64), intent(in) :: xb(n, 2), d(n)
    real(real64), intent(in) :: prm(:), est(:)
    integer(int32), intent(in) :: sw(:)
    integer(int32), intent(inout) :: pi(maxpairs), pj(maxpairs)
    real(real64), intent(inout) :: shx(maxpairs), shy(maxpairs), ivs(maxpairs)
    integer, intent(out) :: npairs, status, bad
!f2py integer intent(hide), depend(xb) :: n = shape(xb, 0)
!f2py integer intent(hide), depend(pi) :: maxpairs = len(pi)
    integer, parameter :: sx(5) = [0, 0, 1, 1, 1], sy(5) = [0, 1, -1, 0, 1]
    integer :: ncx, ncy, nc, i, j, k, cx, cy, jx, jy, c, s, r, nr, kr(2, 5), pery
    real(real64) :: rc, wx, wy, dmax, xi, yi, di, dx, dy, cut, shift, shiftv, sr(2, 5)
    real(real64) :: lx, ly, skin
    integer, allocatable :: icell(:), cstart(:), perm(:), rank(:)
    real(real64), allocatable :: cxs(:), cys(:), cds(:)

    status = st_ok
    bad = 0
    npairs = 0
    if (size(prm) /= nprm .or. size(sw) /= nsw .or. size(est) /= nest) then
      status = st_layout
      return
    end if
    lx = prm(p_lx)
    ly = prm(p_ly)
    skin = skin_in_force(prm, est)
    pery = y_images(sw)
    if (n < 1) return
    call check_range(n, xb, lx, ly, status, bad)
    if (status /= st_ok) return
    dmax = maxval(d)
    rc = dmax + skin                       ! largest pair cutoff of this sample
    if (lx < 2.0_real64 * rc .or. (pery /= 0 .and. ly < 2.0_real64 * rc)) then
      status = st_box
      return
    end if
    ncx = max(2, int(lx / rc))             ! >= 2 and lx >= 2 rc: one image at most
    ncy = max(1, int(ly / rc))
    if (pery /= 0) ncy = max(2, ncy)     ! periodic y: the same argument as in x
    nc = ncx * ncy
    wx = lx / ncx
    wy = ly / ncy
    allocate (icell(n), cstart(nc + 1), perm(n), rank(n), cxs(n), cys(n), cds(n))
    cstart = 0
    do i = 1, n
      cx = min(ncx - 1, max(0, int(xb(i, 1) / wx)))
      ! particles pushed beyond a wall are binned into the edge row
      cy = min(ncy - 1, max(0, floor(xb(i, 2) / wy)))
      c = cy + ncy * cx + 1                ! (cells numbered along y first)
      icell(i) = c
      cstart(c + 1) = cstart(c + 1) + 1
    end do
    cstart(1) = 1
    do c = 1, nc
      cstart(c + 1) = cstart(c + 1) + cstart(c)
    end do
    do i = 1, n                            ! stable: members of a cell in ascending i
      c = icell(i)
      perm(cstart(c)) = i
      cstart(c) = cstart(c) + 1
    end do
    ! cstart(c) now points past cell c; shift back to the starts
    do c = nc, 1, -1
      cstart(c + 1) = cstart(c)
    end do
    cstart(1) = 1
    do k = 1, n
      j = perm(k)
      rank(j) = k
      cxs(k) = xb(j, 1)
      cys(k) = xb(j, 2)
      cds(k) = d(j)
    end do

    do i = 1, n
      xi = xb(i, 1)
      yi = xb(i, 2)
      di = d(i)
      cx = (icell(i) - 1) / ncy
      cy = mod(icell(i) - 1, ncy)
      ! the stencil's cells as runs r of the sorted disks, kr(1:2, r) with their
      ! offsets sr(1:2, r), in the order (0,0), (0,+1), (+1,-1), (+1,0), (+1,+1)
      nr = 0
      if (pery == 0) then
        ! walled in y: cells along y are numbered in a row, so the own cell and the
        ! one above are one run, the three forward ones another (two loop exits a
        ! disk instead of five, each a mispredicted branch; the same pairs in the
        ! same order)
        nr = 2
        kr(1, 1) = rank(i) + 1             ! own cell: only the members after i
        kr(2, 1) = cstart(min(cy + 1, ncy - 1) + ncy * cx + 2) - 1
        sr(:, 1) = 0.0_real64
        jx = cx + 1
        sr(1, 2) = 0.0_real64
        if (jx >= ncx) then
          jx = jx - ncx
          sr(1, 2) = -lx
        end if
        sr(2, 2) = 0.0_real64
        kr(1, 2) = cstart(max(cy - 1, 0) + ncy * jx + 1)
        kr(2, 2) = cstart(min(cy + 1, ncy - 1) + ncy * jx + 2) - 1
      else
        do s = 1, 5
          jy = cy + sy(s)
          shiftv = 0.0_real64
          if (jy < 0) then
            jy = jy + ncy
            shiftv = ly
          else if (jy >= ncy) then
            jy = jy - ncy
            shiftv = -ly
          end if
          jx = cx + sx(s)
          shift = 0.0_real64
          if (jx < 0) then
            jx = jx + ncx
            shift = lx                     ! image of j at x_j - lx: x_i - x_j + lx
          else if (jx >= ncx) then
            jx = jx - ncx
            shift = -lx
          end if
          c = jy + ncy * jx + 1
          nr = nr + 1
          kr(1, nr) = cstart(c)
          kr(2, nr) = cstart(c + 1) - 1
          if (s == 1) kr(1, nr) = rank(i) + 1
          sr(1, nr) = shift
          sr(2, nr) = shiftv
        end do
      end if
      do r = 1, nr
        shift = sr(1, r)
        shiftv = sr(2, r)
        ! branch-free: each candidate is written at npairs + 1 and kept by advancing
        ! npairs (the distance test, kept or not about half the time, was a
        ! mispredicted branch per candidate: most of a build's time); 1/s_ij after
        ! the scan, for the kept pairs only
        do k = kr(1, r), kr(2, r)
          dx = xi - cxs(k) + shift
          dy = yi - cys(k) + shiftv
          cut = 0.5_real64 * (di + cds(k)) + skin
          if (npairs < maxpairs) then      ! (taken but at a full list)
            pi(npairs + 1) = i
            pj(npairs + 1) = perm(k)
            shx(npairs + 1) = shift
            shy(npairs + 1) = shiftv
          end if
          npairs = npairs + merge(1, 0, dx * dx + dy * dy < cut * cut)
        end do
      end do
    end do
    do k = 1, min(npairs, maxpairs)        ! (the same operands as di + cds(k))
      ivs(k) = 2.0_real64 / (d(pi(k)) + d(pj(k)))
    end do
    if (npairs > maxpairs) status = st_capacity
    deallocate (icell, cstart, perm, rank, cxs, cys, cds)
  end subroutine build_list

  ! The disks that can reach a wall or the obstacle before the next list build, from
  ! the positions xb of the build (xref): until then no disk moves more than skin/2
  ! from xb (the rebuild rule), so a wall force (y < w or y > ly - w) or an obstacle
  ! force (r < sigma_obs/2, nearest image) can act only on a disk within skin/2 of
  ! that region at the build; the lists take a whole skin, so that rounding in the
  ! rule's test cannot leave one out.  nb(1) disks bnd(1:nb(1), 1) for the walls
  ! (walls /= 0), nb(2) disks bnd(1:nb(2), 2) for the obstacle (obstacle /= 0), each
  ! ascending, so that the forces' sums over them are those over all disks, bit for
  ! bit (pyflow_forces compute_forces).  A function of xb and the skin in force alone
  ! (skin_in_force).  sw: the switches of the step's forces (run_steps: walls and
  ! obstacle off under the sub-step).
  pure subroutine boundary_list(n, xb, prm, sw, est, nb, bnd)
    integer, intent(in) :: n, sw(nsw)
    real(real64), intent(in) :: xb(n, 2), prm(nprm), est(nest)
    integer, intent(out) :: nb(2), bnd(n, 2)
    integer :: i, walls, obstacle, pery
    real(real64) :: ylo, yhi, cx, cy, dx, dy, reach2, lx, ly, w, sigma_obs, skin
    lx = prm(p_lx)
    ly = prm(p_ly)
    w = prm(p_w)
    sigma_obs = prm(p_sigma_obs)
    skin = skin_in_force(prm, est)
    walls = sw(w_walls)
    obstacle = sw(w_obstacle)
    pery = sw(w_pery)
    nb = 0
    if (walls /= 0) then
      ylo = w + skin
      yhi = ly - w - skin
      do i = 1, n
        if (xb(i, 2) < ylo .or. xb(i, 2) > yhi) then
          nb(1) = nb(1) + 1
          bnd(nb(1), 1) = i
        end if
      end do
    end if
    if (obstacle /= 0) then
      cx = 0.5_real64 * lx
      cy = 0.5_real64 * ly
      reach2 = (0.5_real64 * sigma_obs + skin)**2
      do i = 1, n
        dx = xb(i, 1) - cx                 ! the nearest image, as the force takes it
        if (dx > cx) then
          dx = dx - lx
        else if (dx < -cx) then
          dx = dx + lx
        end if
        dy = xb(i, 2) - cy
        if (pery /= 0) then
          if (dy > cy) then
            dy = dy - ly
          else if (dy < -cy) then
            dy = dy + ly
          end if
        end if
        if (dx * dx + dy * dy < reach2) then
          nb(2) = nb(2) + 1
          bnd(nb(2), 2) = i
        end if
      end do
    end if
  end subroutine boundary_list

  ! The skin the list is built with: est(e_skin) while a Heun predictor's enlarged
  ! skin is in force (pyflow_integrate run_steps), else the nominal prm(p_skin).
  pure real(real64) function skin_in_force(prm, est)
    real(real64), intent(in) :: prm(nprm), est(nest)
    skin_in_force = prm(p_skin)
    if (est(e_skin) > 0.0_real64) skin_in_force = est(e_skin)
  end function skin_in_force

  ! How far back in the disks' order the list's pairs reach, for pyflow_integrate's
  ! fused move: every pair k with pj(k) < pi(k) has pi(k) - pj(k) <= back or
  ! pj(k) <= head.  The pairs reaching back more than n/2 go to head (across the x
  ! seam of a storage in cell order: the first columns' disks, paired with the
  ! last's), the others set back (a few columns of disks in cell order).  When pi
  ! does not ascend through the list (build_list's order) there is no such bound:
  ! back = n, head = 0.  Branch-free passes.
  pure subroutine list_reach(n, npmax, np, pi, pj, back, head)
    integer, intent(in) :: n, npmax, np, pi(npmax), pj(npmax)
    integer, intent(out) :: back, head
!f2py integer intent(hide), depend(pi) :: npmax = len(pi)
    integer :: k, d, fall
    logical :: far
    back = 0
    head = 0
    fall = 0
    do k = 1, np
      d = pi(k) - pj(k)
      far = d > n / 2
      back = max(back, merge(0, d, far))
      head = max(head, merge(pj(k), 0, far))
    end do
    do k = 2, np
      fall = max(fall, pi(k - 1) - pi(k))
    end do
    if (fall > 0) then
      back = n
      head = 0
    end if
  end subroutine list_reach

  ! 1 if the list holds the pairs' y images: the bulk box (periodic in y), or walls
  ! with pairs interacting through the y boundary all the same (sw(w_pairy), the
  ! seed-code scene).
  pure integer function y_images(sw)
    integer, intent(in) :: sw(nsw)
    y_images = max(sw(w_pery), sw(w_pairy))
  end function y_images

end module pyflow_cells
