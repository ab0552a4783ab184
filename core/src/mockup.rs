//! The third (CNC aluminium) mock-up prototype (thesis §6.1, docs/lab.md Mock-up): 36 fiducials
//! at the centres of the tops of 6×6 towers, each milled to its own height.

use nalgebra::Point3;

/// Tower centres along X and along Y (mm).
pub const TOWER_CENTRES_MM: [f64; 6] = [5.0, 23.0, 41.0, 59.0, 77.0, 95.0];

/// Tower heights (mm): row = X rank, column = Y rank (thesis table; its row labels read
/// 1,2,3,4,6,7 through an OCR slip and are ranks 1–6).
pub const TOWER_HEIGHTS_MM: [[f64; 6]; 6] = [
    [19.0, 17.0, 8.0, 29.0, 15.0, 24.0],
    [26.0, 7.0, 28.0, 13.0, 22.0, 23.0],
    [11.0, 16.0, 12.0, 22.0, 8.0, 21.0],
    [4.0, 18.0, 10.0, 28.0, 17.0, 20.0],
    [26.0, 15.0, 17.0, 20.0, 6.0, 26.0],
    [18.0, 11.0, 5.0, 28.0, 20.0, 18.0],
];

/// The 36 fiducials in the model frame M (mm): (x centre, y centre, tower height), X rank
/// major (index = 6·x_rank + y_rank).
pub fn fiducials() -> Vec<Point3<f64>> {
    TOWER_HEIGHTS_MM
        .iter()
        .zip(TOWER_CENTRES_MM)
        .flat_map(|(row, x)| {
            row.iter()
                .zip(TOWER_CENTRES_MM)
                .map(move |(&z, y)| Point3::new(x, y, z))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_matches_the_table() {
        let f = fiducials();
        assert_eq!(f.len(), 36);
        assert_eq!(f[0], Point3::new(5.0, 5.0, 19.0));
        assert_eq!(f[3], Point3::new(5.0, 59.0, 29.0));
        assert_eq!(f[6 * 3], Point3::new(59.0, 5.0, 4.0));
        assert_eq!(f[35], Point3::new(95.0, 95.0, 18.0));
    }
}
