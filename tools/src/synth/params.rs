//! Every parameter of the generative model (docs/DATA.md, "Synthetic scenes", lists them with the same names).
//! Ranges `(a, b)` are uniform draws.

// ---- Road networks ----
/// Probabilities of straight road, curved road, T junction, 4-way intersection.
pub const ROAD_TYPE_P: [f64; 4] = [0.15, 0.20, 0.30, 0.35];
/// Lane width (one per scene), m.
pub const LANE_WIDTH: (f64, f64) = (3.2, 3.8);
/// Probability of a median; its half width, m.
pub const MEDIAN_P: f64 = 0.4;
/// Median half width, m.
pub const MEDIAN_HALF: (f64, f64) = (0.5, 2.0);
/// Lanes per direction on straight / curved roads: probabilities of 1, 2, 3, 4.
pub const ROAD_LANES_P: [f64; 4] = [0.05, 0.30, 0.40, 0.25];
/// Lanes per direction on the main road of an intersection: probabilities of 1, 2, 3.
pub const MAIN_LANES_P: [f64; 3] = [0.15, 0.45, 0.40];
/// Lanes per direction on the crossing (or side) road: probabilities of 1, 2, 3.
pub const CROSS_LANES_P: [f64; 3] = [0.30, 0.45, 0.25];
/// Half length of straight / curved roads (the road spans -L..L around the scene centre), m.
pub const ROAD_HALF_LENGTH: f64 = 160.0;
/// Curved roads: length of one constant-curvature section, m.
pub const CURVE_SECTION: (f64, f64) = (30.0, 90.0);
/// Curved roads: probability that a section is straight.
pub const CURVE_STRAIGHT_P: f64 = 0.25;
/// Curved roads: radius of a curved section (left or right with equal probability), m.
pub const CURVE_RADIUS: (f64, f64) = (50.0, 250.0);
/// Straight / curved roads: probability of a signalised mid-block pedestrian crossing.
pub const CROSSWALK_P: f64 = 0.4;
/// Position of the crossing: the road's middle shifted by up to this, m.
pub const CROSSWALK_SHIFT: f64 = 40.0;
/// Intersections: arm length from the centre, m.
pub const ARM_LENGTH: f64 = 160.0;
/// Intersections: arm direction jitter around multiples of 90 degrees, degrees.
pub const ARM_JITTER_DEG: f64 = 12.0;
/// Intersections: clearance from the widest road edge to the stop lines, m.
pub const CORNER: f64 = 4.0;
/// Probability that an arm with a left turn gets a left-turn pocket.
pub const POCKET_P: f64 = 0.5;
/// Turn pocket length, m.
pub const POCKET_LEN: (f64, f64) = (30.0, 55.0);
/// Turn connectors: Bezier handle length / chord (0.39 ~ a circular quarter arc).
pub const TURN_HANDLE: f64 = 0.39;
/// Two connectors conflict when their points (every 2 m) come closer than this, m.
pub const CONFLICT_DIST: f64 = 2.0;
/// Probability that a 4-way intersection is signalised (else all-way stop).
pub const SIGNAL_P_4WAY: f64 = 0.7;
/// Probability that a T junction is signalised (else the side road has a stop sign).
pub const SIGNAL_P_T: f64 = 0.5;
/// Signal green time per phase group, s.
pub const GREEN: (f64, f64) = (10.0, 25.0);
/// Signal yellow time, s.
pub const YELLOW: f64 = 3.0;
/// Signal all-red time, s.
pub const ALL_RED: f64 = 1.5;
/// Sidewalk centre beyond the carriageway's outer edge, m.
pub const SIDEWALK_OFFSET: f64 = 3.0;
/// Parked car centre beyond the carriageway's outer edge, m.
pub const PARKING_OFFSET: f64 = 1.1;
/// No parking this close to an intersection's stop line, m.
pub const PARKING_CLEARANCE: f64 = 20.0;

// ---- Vehicles ----
/// Speed limit (one per scene), m/s (30..60 km/h).
pub const SPEED_LIMIT: (f64, f64) = (8.3, 16.7);
/// A vehicle's desired speed is the limit times this factor.
pub const SPEED_FACTOR: (f64, f64) = (0.8, 1.15);
/// Probability that a vehicle is slow; its desired speed, m/s.
pub const SLOW_P: f64 = 0.05;
/// Desired speed of a slow vehicle, m/s.
pub const SLOW_SPEED: (f64, f64) = (1.5, 4.0);
/// Lateral acceleration allowed in turns (connector speed cap = sqrt(A_LAT * R), R = chord / sqrt 2), m/s^2.
pub const A_LAT: f64 = 2.0;
/// Lower bound of the turn speed cap, m/s.
pub const MIN_TURN_SPEED: f64 = 3.0;
/// IDM maximum acceleration a, m/s^2.
pub const IDM_A: (f64, f64) = (0.8, 2.0);
/// IDM comfortable deceleration b, m/s^2.
pub const IDM_B: (f64, f64) = (1.5, 2.5);
/// IDM time headway T, s.
pub const IDM_T: (f64, f64) = (0.9, 1.8);
/// IDM jam distance s0, m.
pub const IDM_S0: (f64, f64) = (1.5, 3.0);
/// IDM acceleration exponent delta (the code computes `(v / v0)^4` as two squarings).
pub const IDM_DELTA: i32 = 4;
/// Hardest braking, m/s^2.
pub const MAX_DECEL: f64 = 8.0;
/// Deceleration a driver accepts to stop at a yellow light, m/s^2.
pub const YELLOW_DECEL: f64 = 3.0;
/// Wait at a stop sign after stopping, s.
pub const STOP_WAIT: (f64, f64) = (0.5, 2.0);
/// A yielding driver decides this far (plus its comfortable stopping distance) before the lane end, m.
pub const DECISION_DIST: f64 = 8.0;
/// A yielding driver lets a priority vehicle go when it would reach its stop line within this time, s.
pub const GAP_ACCEPT: f64 = 4.0;
/// Car length, m.
pub const CAR_LENGTH: (f64, f64) = (4.0, 5.2);
/// Probability of a truck or bus; its length, m.
pub const TRUCK_P: f64 = 0.08;
/// Truck or bus length, m.
pub const TRUCK_LENGTH: (f64, f64) = (8.0, 12.0);
/// Probabilities of straight, left, right at an intersection (renormalised over the movements an arm has).
pub const MOVEMENT_P: [f64; 3] = [0.5, 0.25, 0.25];
/// Probability of a discretionary lane change (when an adjacent lane goes the same way).
pub const LANE_CHANGE_P: f64 = 0.25;
/// Lane change duration, s (its length is this times the desired speed).
pub const LANE_CHANGE_TIME: (f64, f64) = (3.0, 5.0);
/// Lane change length bounds, m.
pub const LANE_CHANGE_LEN: (f64, f64) = (15.0, 60.0);
/// Arrivals per entry lane (Poisson, one rate per scene), vehicles/s.
pub const ARRIVAL_RATE: (f64, f64) = (0.08, 0.35);
/// Simulated time before frame 0, s (signals and queues settle).
pub const WARMUP: (f64, f64) = (8.0, 25.0);
/// Simulation step = frame period, s (10 Hz).
pub const DT: f64 = 0.1;
/// Look-ahead for leaders, stop lines and curves, m.
pub const LOOKAHEAD: f64 = 100.0;

// ---- Other agents ----
/// Probability that a carriageway has parked cars; their number.
pub const PARKED_P: f64 = 0.35;
/// Parked cars per carriageway that has some.
pub const PARKED_N: (usize, usize) = (1, 4);
/// Pedestrians per scene.
pub const PEDESTRIANS: (usize, usize) = (0, 6);
/// Pedestrian walking speed, m/s.
pub const WALK_SPEED: (f64, f64) = (0.9, 1.6);

// ---- Target and observation ----
/// The target's position at t = 19 lies within this distance of the network's centre, m.
pub const TARGET_RADIUS: f64 = 55.0;
/// The target moves at least this far over frames 0..19, m.
pub const TARGET_MIN_HISTORY: f64 = 3.0;
/// Target choice weight of a vehicle that turns (heading change > 30 degrees over frames 19..49).
pub const TARGET_W_TURN: f64 = 6.0;
/// Target choice weight of a vehicle that changes lanes during the window.
pub const TARGET_W_LANE_CHANGE: f64 = 3.0;
/// Lanes are cut to the square of this half side around the target at t = 19, aligned with its heading, m.
pub const MAP_HALF: f64 = 64.0;
/// Agents are observed (frames 0..19) inside the square of this half side (same frame), m.
pub const SENSOR_HALF: f64 = 62.0;
/// Maximum length of one lane instance (longer lane pieces are cut into equal parts), m.
pub const SEGMENT_MAX: f64 = 20.0;
/// Point spacing of lane instances, m.
pub const LANE_POINT_STEP: f64 = 1.0;
/// Tracking noise sigma per coordinate (one per scene), m.
pub const NOISE_SIGMA: (f64, f64) = (0.02, 0.06);
/// Independent missing-frame probability of non-target agents.
pub const MISS_P: f64 = 0.04;
/// Probability of an occlusion gap in a non-target track; its length in frames.
pub const OCCLUSION_P: f64 = 0.2;
/// Occlusion gap length, frames.
pub const OCCLUSION_LEN: (usize, usize) = (3, 12);
/// Probability that a non-target track starts late (first frame uniform in 1..19).
pub const LATE_START_P: f64 = 0.15;
/// Probability that a non-target track ends early (last frame uniform in 10..48).
pub const EARLY_END_P: f64 = 0.10;
/// World offset x (UTM easting-like), m.
pub const WORLD_X: (f64, f64) = (3.0e5, 7.0e5);
/// World offset y (UTM northing-like), m.
pub const WORLD_Y: (f64, f64) = (4.2e6, 4.8e6);
/// Attempts (fresh network and traffic) before a scene gives up finding a target.
pub const ATTEMPTS: usize = 32;
