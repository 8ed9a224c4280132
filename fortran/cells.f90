! Linked-cell binning of the channel and the Verlet half list built from it.
!
! Geometry (paper, "Simulation methods"): periodic in x with period lx, walls in y
! (no wrapping in y).  A pair (i, j), i < j, enters the list when its distance is
! below s_ij + skin, s_ij = (sigma_i + sigma_j)/2 (the paper's sigma_ij).  With the
! rebuild rule of integrate.f90 (largest displacement since the build > skin/2) no
! pair can come into contact (r < s_ij) before the next build.
!
! The list is flat, ordered by i: pair k is (pi(k), pj(k)), pi < pj, with the x
! offset shx(k) that turns x_i - x_j into the minimum-image separation for the
! positions the list was built from, and ivs(k) = 1/s_ij (so the force loop needs
! no division by s_ij and no gather of the diameters).  No state is kept between
! calls.
module pyflow_cells
  implicit none
  private
  public :: wrap_x, build_list

contains

  ! Wrap x into [0, lx) and count the periods crossed in img (unwrapped x = x + img lx).
  subroutine wrap_x(n, x, img, lx)
    integer, intent(in) :: n
    real(8), intent(inout) :: x(n, 2)
    integer, intent(inout) :: img(n)
    real(8), intent(in) :: lx
    integer :: i, m
    do i = 1, n
      if (x(i, 1) >= 0d0 .and. x(i, 1) < lx) cycle
      m = floor(x(i, 1) / lx)
      x(i, 1) = x(i, 1) - m * lx
      ! floor/multiply can land on the boundary by rounding: fix it exactly
      if (x(i, 1) >= lx) then
        x(i, 1) = x(i, 1) - lx
        m = m + 1
      end if
      if (x(i, 1) < 0d0) then
        x(i, 1) = x(i, 1) + lx
        m = m - 1
      end if
      img(i) = img(i) + m
    end do
  end subroutine wrap_x

  ! Build the half list from positions xb (x already in [0, lx)).
  ! status: 0 ok; 1 list capacity maxpairs too small (npairs returns the size
  ! needed, nothing is truncated silently); 2 non-finite position (bad = particle);
  ! 3 box too short in x for the minimum image (lx < 2 (sigma_max + skin)).
  subroutine build_list(n, xb, d, lx, ly, skin, maxpairs, pi, pj, shx, ivs, &
                        npairs, status, bad)
    integer, intent(in) :: n, maxpairs
    real(8), intent(in) :: xb(n, 2), d(n), lx, ly, skin
    integer, intent(inout) :: pi(maxpairs), pj(maxpairs)
    real(8), intent(inout) :: shx(maxpairs), ivs(maxpairs)
    integer, intent(out) :: npairs, status, bad
    integer :: ncx, ncy, i, j, cx, cy, ix, iy, jx, c
    real(8) :: rc, wx, wy, dmax, xi, yi, di, dx, dy, cut, shift
    integer, allocatable :: head(:), next(:), icell(:)

    status = 0
    bad = 0
    npairs = 0
    if (n < 1) return
    do i = 1, n
      if (.not. (abs(xb(i, 1)) <= huge(1d0) .and. abs(xb(i, 2)) <= huge(1d0))) then
        status = 2
        bad = i
        return
      end if
    end do
    dmax = maxval(d)
    rc = dmax + skin                       ! largest pair cutoff of this sample
    if (lx < 2d0 * rc) then
      status = 3
      return
    end if
    ncx = max(2, int(lx / rc))             ! >= 2 and lx >= 2 rc: one image at most
    ncy = max(1, int(ly / rc))
    wx = lx / ncx
    wy = ly / ncy
    allocate (head(ncx * ncy), next(n), icell(n))
    head = 0
    do i = n, 1, -1                        ! reverse, so each cell lists ascending i
      cx = min(ncx - 1, max(0, int(xb(i, 1) / wx)))
      ! particles pushed beyond a wall are binned into the edge row
      cy = min(ncy - 1, max(0, floor(xb(i, 2) / wy)))
      c = cx + ncx * cy + 1
      icell(i) = c
      next(i) = head(c)
      head(c) = i
    end do

    do i = 1, n
      xi = xb(i, 1)
      yi = xb(i, 2)
      di = d(i)
      cx = mod(icell(i) - 1, ncx)
      cy = (icell(i) - 1) / ncx
      do iy = cy - 1, cy + 1
        if (iy < 0 .or. iy >= ncy) cycle
        do ix = cx - 1, cx + 1
          jx = ix
          shift = 0d0
          if (jx < 0) then
            jx = jx + ncx
            shift = lx                     ! image of j at x_j - lx: x_i - x_j + lx
          else if (jx >= ncx) then
            jx = jx - ncx
            shift = -lx
          end if
          j = head(jx + ncx * iy + 1)
          do while (j > 0)
            if (j > i) then
              dx = xi - xb(j, 1) + shift
              dy = yi - xb(j, 2)
              cut = 0.5d0 * (di + d(j)) + skin
              if (dx * dx + dy * dy < cut * cut) then
                npairs = npairs + 1
                if (npairs <= maxpairs) then
                  pi(npairs) = i
                  pj(npairs) = j
                  shx(npairs) = shift
                  ivs(npairs) = 2d0 / (di + d(j))
                end if
              end if
            end if
            j = next(j)
          end do
        end do
      end do
    end do
    if (npairs > maxpairs) status = 1
    deallocate (head, next, icell)
  end subroutine build_list

end module pyflow_cells
