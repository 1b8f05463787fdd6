//! A local detour around what blocks the approach or a sub-goal: the shortest path
//! (Dijkstra, from the `pathfinding` crate) over a small occupancy grid of the
//! remembered obstacle points, to the nearest place from which the line to the target
//! is clear, or to the sub-goal's end.
//!
//! The grid is the [`sensed_region`](super::sensed_region)'s: floor cells of
//! [`CELL_M`] in the odometry frame, within `range_m` of the start. A cell is free when
//! its centre is more than `clearance_m` (the footprint's half width plus the safety
//! margin) from every obstacle point and the camera has seen it.
//! The base is planned as a disc of that radius, and the path's corners and its end
//! (where it turns in place) keep `turn_clearance_m`; the safety filter still guards
//! the real footprint while the detour is driven. For the approach, a goal is a free cell
//! at least `resume_distance_m` from the target from which the straight line towards
//! the target is free up to `ready_distance_m` from it (where the base will stand at
//! `Ready`: the target's own furniture is beyond); for a sub-goal, the cell of its end. The path is shortened to the cells between which
//! the straight line stays free ([`Detour::waypoints`]).

use std::collections::HashMap;

use pathfinding::directed::dijkstra::dijkstra;
use tonav_core::nalgebra::{Point3, Vector2};

use super::sensed_region::{CELL_M, Cell, cell_of, centre_of};

/// Where a detour ends.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum DetourGoal {
    /// Where the approach can resume: at least `resume_distance_m` from the target, with
    /// the line towards it free up to `ready_distance_m` from it (odometry frame, m).
    SeeTarget {
        /// The target.
        target_xy: Vector2<f64>,
        /// A goal is at least this far from the target.
        resume_distance_m: f64,
        /// Where the base will stand at `Ready`.
        ready_distance_m: f64,
    },
    /// A sub-goal's end: the cell holding `xy` (odometry frame, m).
    Reach {
        /// The point.
        xy: Vector2<f64>,
    },
}

/// Whether the floor at a point (odometry frame) has been seen.
pub(crate) type SeenFloor<'a> = &'a dyn Fn(&Vector2<f64>) -> bool;

/// What a detour is planned from.
pub(crate) struct DetourProblem<'a> {
    /// Where the base centre starts, odometry frame, m.
    pub(crate) start_xy: Vector2<f64>,
    /// Where it ends.
    pub(crate) goal: DetourGoal,
    /// Obstacle points (odometry frame, between the obstacle heights), m.
    pub(crate) obstacles: &'a [Point3<f64>],
    /// The planned disc's radius: a free cell's centre is farther from every point, m.
    pub(crate) clearance_m: f64,
    /// Where the base turns (the path's corners and its end) it needs this much, m: the
    /// radius its footprint sweeps turning in place, plus the margin.
    pub(crate) turn_clearance_m: f64,
    /// Only cells within this of the start are considered, m.
    pub(crate) range_m: f64,
    /// Whether the floor at a point has been seen.
    pub(crate) seen: SeenFloor<'a>,
}

/// A planned detour.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Detour {
    /// The corners of the shortened path after the start, the goal last, odometry
    /// frame, m.
    pub(crate) waypoints: Vec<Vector2<f64>>,
    /// The length of the shortened path, m.
    pub(crate) length_m: f64,
}

/// Path costs: a straight step, a diagonal one (10 √2, rounded).
const STRAIGHT: u32 = 10;
const DIAGONAL: u32 = 14;

struct Grid<'a> {
    problem: &'a DetourProblem<'a>,
    /// Obstacle points per cell.
    buckets: HashMap<Cell, Vec<Vector2<f64>>>,
    reach: i64,
    start: Cell,
}

impl Grid<'_> {
    fn blocked_by_obstacles(&self, xy: &Vector2<f64>) -> bool {
        self.within(xy, self.problem.clearance_m)
    }

    /// Room to turn in place at `xy`.
    fn turnable(&self, xy: &Vector2<f64>) -> bool {
        !self.within(xy, self.problem.turn_clearance_m)
    }

    /// Some obstacle point within `radius_m` of `xy`.
    fn within(&self, xy: &Vector2<f64>, radius_m: f64) -> bool {
        let (ci, cj) = cell_of(xy);
        let r2 = radius_m * radius_m;
        (ci - self.reach..=ci + self.reach).any(|i| {
            (cj - self.reach..=cj + self.reach).any(|j| {
                self.buckets
                    .get(&(i, j))
                    .is_some_and(|ps| ps.iter().any(|p| (p - xy).norm_squared() <= r2))
            })
        })
    }

    fn in_range(&self, c: Cell) -> bool {
        (centre_of(c) - self.problem.start_xy).norm() <= self.problem.range_m
    }

    fn free(&self, c: Cell) -> bool {
        if c == self.start {
            return true;
        }
        let xy = centre_of(c);
        self.in_range(c) && (self.problem.seen)(&xy) && !self.blocked_by_obstacles(&xy)
    }

    /// The straight line from `a` to `b` clear of the obstacles (sampled every quarter
    /// cell; the sensed region is not asked: the camera looks along it).
    fn line_clear(&self, a: &Vector2<f64>, b: &Vector2<f64>) -> bool {
        let n = ((b - a).norm() / (CELL_M / 4.0)).ceil().max(1.0) as usize;
        (0..=n).all(|k| !self.blocked_by_obstacles(&(a + (b - a) * (k as f64 / n as f64))))
    }

    /// The straight line from `a` to `b` through free cells only.
    fn walkable(&self, a: &Vector2<f64>, b: &Vector2<f64>) -> bool {
        let n = ((b - a).norm() / (CELL_M / 4.0)).ceil().max(1.0) as usize;
        (0..=n).all(|k| self.free(cell_of(&(a + (b - a) * (k as f64 / n as f64)))))
    }

    fn is_goal(&self, c: Cell) -> bool {
        match self.problem.goal {
            DetourGoal::SeeTarget {
                target_xy,
                resume_distance_m,
                ready_distance_m,
            } => {
                let xy = centre_of(c);
                c != self.start
                    && self.turnable(&xy)
                    && (target_xy - xy).norm() >= resume_distance_m
                    && self.line_clear(&xy, &ready_point(&xy, &target_xy, ready_distance_m))
            }
            DetourGoal::Reach { xy } => c == cell_of(&xy),
        }
    }

    /// The start is already where the detour would end (or, for a target, sees it).
    fn start_suffices(&self) -> bool {
        let start = &self.problem.start_xy;
        match self.problem.goal {
            DetourGoal::SeeTarget {
                target_xy,
                ready_distance_m,
                ..
            } => self.line_clear(start, &ready_point(start, &target_xy, ready_distance_m)),
            DetourGoal::Reach { xy } => self.line_clear(start, &xy),
        }
    }

    fn successors(&self, c: Cell) -> Vec<(Cell, u32)> {
        let mut next = Vec::with_capacity(8);
        for (di, dj) in [
            (1, 0),
            (-1, 0),
            (0, 1),
            (0, -1),
            (1, 1),
            (1, -1),
            (-1, 1),
            (-1, -1),
        ] {
            let n = (c.0 + di, c.1 + dj);
            let diagonal = di != 0 && dj != 0;
            // A diagonal step needs both cells it cuts past free as well.
            if self.free(n)
                && (!diagonal || (self.free((c.0 + di, c.1)) && self.free((c.0, c.1 + dj))))
            {
                next.push((n, if diagonal { DIAGONAL } else { STRAIGHT }));
            }
        }
        next
    }
}

/// The point `distance_m` from `target` towards `from`.
fn ready_point(from: &Vector2<f64>, target: &Vector2<f64>, distance_m: f64) -> Vector2<f64> {
    let to_target = target - from;
    target - to_target * (distance_m / to_target.norm().max(f64::EPSILON))
}

/// The shortest detour to its goal; `None` when there is none within `range_m`, or the
/// straight line from the start already is clear (no detour helps).
pub(crate) fn plan_detour(problem: &DetourProblem<'_>) -> Option<Detour> {
    let mut buckets: HashMap<Cell, Vec<Vector2<f64>>> = HashMap::new();
    let near = problem.range_m + problem.clearance_m.max(problem.turn_clearance_m) + CELL_M;
    for p in problem.obstacles {
        let xy = p.coords.xy();
        if (xy - problem.start_xy).norm() <= near {
            buckets.entry(cell_of(&xy)).or_default().push(xy);
        }
    }
    let grid = Grid {
        problem,
        buckets,
        reach: (problem.clearance_m.max(problem.turn_clearance_m) / CELL_M).ceil() as i64 + 1,
        start: cell_of(&problem.start_xy),
    };
    if grid.start_suffices() {
        return None;
    }
    let (cells, _) = dijkstra(&grid.start, |c| grid.successors(*c), |c| grid.is_goal(*c))?;
    // Shorten: from each corner, the farthest later cell the straight line reaches
    // that leaves room to turn there (the end always counts), else the farthest.
    let points: Vec<Vector2<f64>> = std::iter::once(problem.start_xy)
        .chain(cells[1..].iter().map(|c| centre_of(*c)))
        .collect();
    let mut waypoints = Vec::new();
    let mut at = 0;
    while at + 1 < points.len() {
        let reach = |turn: bool| {
            (at + 1..points.len()).rev().find(|&j| {
                (!turn || j + 1 == points.len() || grid.turnable(&points[j]))
                    && grid.walkable(&points[at], &points[j])
            })
        };
        // No corner with room to turn in sight: the farthest reachable cell.
        let next = reach(true).or_else(|| reach(false)).unwrap_or(at + 1);
        waypoints.push(points[next]);
        at = next;
    }
    let mut length_m = 0.0;
    let mut from = problem.start_xy;
    for w in &waypoints {
        length_m += (w - from).norm();
        from = *w;
    }
    Some(Detour {
        waypoints,
        length_m,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A post (a ring of points, radius 0.06 m) at `(x, y)`.
    fn post(x: f64, y: f64) -> Vec<Point3<f64>> {
        (0..16)
            .map(|k| {
                let a = f64::from(k) * std::f64::consts::TAU / 16.0;
                Point3::new(x + 0.06 * a.cos(), y + 0.06 * a.sin(), 0.5)
            })
            .collect()
    }

    /// A wall along y at `x`, from `y0` to `y1`.
    fn wall(x: f64, y0: f64, y1: f64) -> Vec<Point3<f64>> {
        let n = ((y1 - y0) / 0.05) as usize;
        (0..=n)
            .map(|k| Point3::new(x, y0 + 0.05 * k as f64, 0.5))
            .collect()
    }

    fn problem<'a>(obstacles: &'a [Point3<f64>]) -> DetourProblem<'a> {
        DetourProblem {
            start_xy: Vector2::new(0.0, 0.0),
            goal: DetourGoal::SeeTarget {
                target_xy: Vector2::new(2.0, 0.0),
                resume_distance_m: 1.0,
                ready_distance_m: 0.6,
            },
            obstacles,
            clearance_m: 0.27,
            turn_clearance_m: 0.49,
            range_m: 2.0,
            seen: &|_| true,
        }
    }

    fn clearance(path: &[Vector2<f64>], start: Vector2<f64>, obstacles: &[Point3<f64>]) -> f64 {
        let mut worst = f64::INFINITY;
        let mut from = start;
        for w in path {
            for k in 0..=100 {
                let p = from + (w - from) * (f64::from(k) / 100.0);
                for o in obstacles {
                    worst = worst.min((o.coords.xy() - p).norm());
                }
            }
            from = *w;
        }
        worst
    }

    #[test]
    fn a_post_on_the_line_is_passed_beside_to_a_clear_line() {
        let obstacles = post(0.6, 0.02);
        let d = plan_detour(&problem(&obstacles)).unwrap();
        let goal = *d.waypoints.last().unwrap();
        // The goal sees the target past the post and is short of the resume distance.
        assert!((goal - Vector2::new(2.0, 0.0)).norm() >= 1.0, "{d:?}");
        assert!(goal.y.abs() > 0.1, "{d:?}");
        // Every point of the path keeps the clearance (less half a cell of rounding).
        assert!(
            clearance(&d.waypoints, Vector2::zeros(), &obstacles) >= 0.27 - CELL_M / 2.0,
            "{d:?}"
        );
        assert!(d.length_m < 1.5, "{d:?}");
    }

    #[test]
    fn a_clear_line_needs_no_detour_and_a_closed_room_has_none() {
        // Nothing in the way: the start is not a detour.
        assert_eq!(plan_detour(&problem(&[])), None);
        // A wall across everything within range.
        let blocked = wall(0.5, -2.5, 2.5);
        assert_eq!(plan_detour(&problem(&blocked)), None);
        // The same wall with a 0.8 m gap at y = 1: through it.
        let mut gap = wall(0.5, -2.5, 0.6);
        gap.extend(wall(0.5, 1.4, 2.5));
        let d = plan_detour(&problem(&gap)).unwrap();
        // The goal's line to the target crosses the wall inside the gap.
        let g = d.waypoints.last().unwrap();
        let y_at_wall = g.y + (0.0 - g.y) * (0.5 - g.x) / (2.0 - g.x);
        assert!(g.x < 0.5 && (0.6..1.4).contains(&y_at_wall), "{d:?}");
    }

    #[test]
    fn a_sub_goal_end_behind_a_post_is_reached_around_it() {
        let obstacles = post(0.6, 0.0);
        let mut p = problem(&obstacles);
        p.goal = DetourGoal::Reach {
            xy: Vector2::new(1.2, 0.0),
        };
        let d = plan_detour(&p).unwrap();
        assert_eq!(
            cell_of(d.waypoints.last().unwrap()),
            cell_of(&Vector2::new(1.2, 0.0))
        );
        assert!(
            clearance(&d.waypoints, Vector2::zeros(), &obstacles) >= 0.27 - CELL_M / 2.0,
            "{d:?}"
        );
        // A free end needs no detour.
        p.goal = DetourGoal::Reach {
            xy: Vector2::new(0.0, 1.0),
        };
        assert_eq!(plan_detour(&p), None);
    }

    #[test]
    fn unseen_floor_is_not_planned_over() {
        let obstacles = post(0.6, 0.0);
        // Only the floor with y > -0.05 was seen: the detour goes left.
        let seen = |xy: &Vector2<f64>| xy.y > -0.05;
        let mut p = problem(&obstacles);
        p.seen = &seen;
        let d = plan_detour(&p).unwrap();
        assert!(d.waypoints.iter().all(|w| w.y > -0.05), "{d:?}");
        // Nothing seen beside the start: no detour.
        let seen = |xy: &Vector2<f64>| xy.y.abs() < 0.05;
        p.seen = &seen;
        assert_eq!(plan_detour(&p), None);
    }
}
