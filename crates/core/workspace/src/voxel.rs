//! Occupied voxels and their 26-connected components.

use nalgebra::Vector3;
use std::collections::HashSet;

/// The voxel of a point: `floor(p / edge)` per axis.
pub fn voxel_of(p: &Vector3<f64>, edge: f64) -> [i64; 3] {
    [p.x, p.y, p.z].map(|v| (v / edge).floor() as i64)
}

/// Sizes of the 26-connected components of a voxel set (voxels sharing a face, an edge or a
/// corner are connected), largest first.
pub fn components(voxels: &HashSet<[i64; 3]>) -> Vec<usize> {
    let mut seen: HashSet<[i64; 3]> = HashSet::with_capacity(voxels.len());
    let mut sizes = Vec::new();
    let mut stack = Vec::new();
    for &start in voxels {
        if !seen.insert(start) {
            continue;
        }
        let mut size = 0;
        stack.push(start);
        while let Some(v) = stack.pop() {
            size += 1;
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        let n = [v[0] + dx, v[1] + dy, v[2] + dz];
                        if voxels.contains(&n) && seen.insert(n) {
                            stack.push(n);
                        }
                    }
                }
            }
        }
        sizes.push(size);
    }
    sizes.sort_unstable_by(|a, b| b.cmp(a));
    sizes
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set(v: &[[i64; 3]]) -> HashSet<[i64; 3]> {
        v.iter().copied().collect()
    }

    #[test]
    fn corners_connect_and_gaps_split() {
        // A corner neighbour joins; one empty voxel between splits.
        assert_eq!(components(&set(&[[0, 0, 0], [1, 1, 1]])), vec![2]);
        assert_eq!(components(&set(&[[0, 0, 0], [2, 0, 0]])), vec![1, 1]);
        assert_eq!(
            components(&set(&[[0, 0, 0], [0, 1, 0], [5, 5, 5], [0, 2, 1]])),
            vec![3, 1]
        );
        assert!(components(&HashSet::new()).is_empty());
    }

    #[test]
    fn voxel_index_floors_negative_coordinates() {
        let p = Vector3::new(-0.001, 0.0, 0.0399);
        assert_eq!(voxel_of(&p, 0.02), [-1, 0, 1]);
    }
}
