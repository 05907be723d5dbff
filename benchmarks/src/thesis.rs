//! Reference numbers transcribed from the thesis (`shared/spec/thesis.md`), for the tables
//! that set our results next to them (`thesis_tables`, `network_tables`). Reference data to
//! compare with, not results; one copy for every bench.

/// Cases in the order of the thesis tables.
pub const CASES: [&str; 10] = [
    "mono37", "mono100", "mono200", "mono500", "mono1000", "bi860", "bi1047", "mono1600",
    "poly1449", "poly1164",
];

/// Thesis mean, SD (mN) and COV (%) of |F| at S = 0.7, 0.5, 0.3 (Tab. 5.1; 5.2 and 5.3 "all
/// particles"; 5.4 as decoded from its shifted rows: COV = SD / mean checks every triple).
pub fn forces(case: &str) -> Option<[(f64, f64, f64); 3]> {
    Some(match case {
        "mono37" => [
            (0.145, 0.043, 29.7),
            (0.246, 0.066, 27.0),
            (0.148, 0.061, 41.2),
        ],
        "mono100" => [
            (0.175, 0.055, 31.6),
            (0.145, 0.055, 37.6),
            (0.141, 0.054, 38.1),
        ],
        "mono200" => [
            (0.112, 0.037, 33.0),
            (0.105, 0.029, 27.7),
            (0.187, 0.063, 33.9),
        ],
        "mono500" => [
            (0.088, 0.018, 21.0),
            (0.150, 0.050, 33.4),
            (0.088, 0.035, 39.9),
        ],
        "mono1000" => [
            (0.066, 0.017, 25.9),
            (0.055, 0.015, 27.8),
            (0.097, 0.042, 43.6),
        ],
        "bi860" => [
            (0.040, 0.069, 170.3),
            (0.083, 0.147, 176.9),
            (0.028, 0.048, 171.9),
        ],
        "bi1047" => [
            (0.119, 0.101, 84.6),
            (0.029, 0.023, 78.0),
            (0.066, 0.052, 78.2),
        ],
        "mono1600" => [
            (0.286, 0.089, 31.1),
            (0.146, 0.048, 32.96),
            (0.196, 0.073, 37.13),
        ],
        "poly1449" => [
            (0.206, 0.096, 46.4),
            (0.127, 0.057, 45.09),
            (0.277, 0.145, 52.42),
        ],
        "poly1164" => [
            (0.156, 0.105, 67.3),
            (0.205, 0.140, 68.67),
            (0.286, 0.210, 73.51),
        ],
        _ => return None,
    })
}

/// Thesis mean, SD (mN), COV (%) of the per-step maximum |F| over the drying (Tab. 5.5-5.7).
// 0.318 mN is a table entry, not an approximation of 1/pi.
#[allow(clippy::approx_constant)]
pub fn max_force(case: &str) -> Option<(f64, f64, f64)> {
    Some(match case {
        "mono37" => (0.334, 0.077, 23.1),
        "mono100" => (0.230, 0.058, 25.3),
        "mono200" => (0.263, 0.084, 32.1),
        "mono500" => (0.198, 0.061, 30.7),
        "mono1000" => (0.176, 0.057, 32.5),
        "bi860" => (0.680, 0.289, 42.4),
        "bi1047" => (0.867, 0.318, 36.7),
        "mono1600" => (0.482, 0.176, 36.5),
        "poly1449" => (0.539, 0.171, 31.8),
        "poly1164" => (1.027, 0.308, 30.0),
        _ => return None,
    })
}

/// Thesis mean particle radius (mm, Tab. 4.5).
pub fn mean_radius_mm(case: &str) -> Option<f64> {
    table_4_5(case).map(|t| t.3)
}

/// Thesis bonds initiated, broken and damage % with Tab. 4.1 strengths (Tab. 6.1, 6.3, 6.5).
pub fn damage(case: &str) -> Option<(u64, u64, f64)> {
    Some(match case {
        "mono37" => (65, 0, 0.0),
        "mono100" => (208, 0, 0.0),
        "mono200" => (446, 0, 0.0),
        "mono500" => (1209, 70, 5.8),
        "mono1000" => (2537, 238, 9.4),
        "bi860" => (1576, 1576, 100.0),
        "bi1047" => (2628, 370, 14.08),
        "mono1600" => (3364, 265, 7.9),
        "poly1449" => (3641, 760, 20.9),
        "poly1164" => (2700, 1001, 37.1),
        _ => return None,
    })
}

/// Thesis damage with half the Tab. 4.1 strengths (Tab. 6.2, 6.4).
pub fn damage_half(case: &str) -> Option<(u64, u64, f64)> {
    Some(match case {
        "mono37" => (64, 3, 4.7),
        "mono100" => (208, 48, 23.1),
        "mono200" => (443, 53, 12.0),
        "mono500" => (1208, 409, 33.9),
        "mono1000" => (2534, 1183, 46.7),
        "bi860" => (1576, 1576, 100.0),
        "bi1047" => (2625, 2625, 100.0),
        _ => return None,
    })
}

/// Thesis Tab. 4.5 of one aggregate: main-network pores, throats, porosity, mean particle
/// radius (mm).
pub type Table45 = (u64, u64, f64, f64);

/// Thesis Tab. 4.5 of `case`.
pub fn table_4_5(case: &str) -> Option<Table45> {
    Some(match case {
        "mono37" => (164, 312, 0.445, 0.501),
        "mono100" => (498, 971, 0.437, 0.364),
        "mono200" => (1016, 2001, 0.411, 0.298),
        "mono500" => (2719, 5387, 0.403, 0.222),
        "mono1000" => (5539, 11001, 0.391, 0.178),
        "bi860" => (4328, 8627, 0.408, 0.123),
        "bi1047" => (5640, 11193, 0.389, 0.166),
        "mono1600" => (8938, 17771, 0.381, 0.409),
        "poly1449" => (8007, 15919, 0.379, 0.409),
        "poly1164" => (6234, 12402, 0.365, 0.415),
        _ => return None,
    })
}

/// Thesis Tab. 4.9 (mm, mm, %): pore radius, entry radius, mass-transfer radius, each (mean,
/// SD, COV); the five small monodisperse aggregates only.
pub fn table_4_9(case: &str) -> Option<[(f64, f64, f64); 3]> {
    Some(match case {
        "mono37" => [
            (0.2805, 0.0585, 20.85),
            (0.1756, 0.0775, 44.15),
            (0.4183, 0.0430, 10.28),
        ],
        "mono100" => [
            (0.1944, 0.0403, 20.75),
            (0.1278, 0.0623, 48.76),
            (0.3037, 0.0291, 9.58),
        ],
        "mono200" => [
            (0.1512, 0.0301, 19.91),
            (0.0865, 0.0454, 52.43),
            (0.2430, 0.0203, 8.36),
        ],
        "mono500" => [
            (0.1089, 0.0204, 18.77),
            (0.0651, 0.0344, 52.85),
            (0.1807, 0.0145, 8.00),
        ],
        "mono1000" => [
            (0.0856, 0.0147, 17.17),
            (0.0493, 0.0263, 53.24),
            (0.1372, 0.0049, 3.54),
        ],
        _ => return None,
    })
}
