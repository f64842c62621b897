//! Occupied voxels and their 26-connected components.

use nalgebra::Vector3;
use std::collections::HashSet;
use std::hash::{BuildHasherDefault, Hasher};

/// A set of voxel indices with a cheap multiplicative hash (voxel keys are not adversarial;
/// the default SipHash took a quarter of an analysis).
pub type VoxelSet = HashSet<[i64; 3], BuildHasherDefault<VoxelHasher>>;

/// Multiply-rotate hashing of integer keys (the FxHash scheme).
#[derive(Debug, Default, Clone, Copy)]
pub struct VoxelHasher(u64);

impl Hasher for VoxelHasher {
    fn finish(&self) -> u64 {
        self.0
    }

    fn write(&mut self, bytes: &[u8]) {
        for chunk in bytes.chunks(8) {
            let mut b = [0u8; 8];
            b[..chunk.len()].copy_from_slice(chunk);
            self.write_u64(u64::from_le_bytes(b));
        }
    }

    fn write_u64(&mut self, v: u64) {
        self.0 = (self.0.rotate_left(5) ^ v).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }

    fn write_i64(&mut self, v: i64) {
        self.write_u64(v as u64);
    }

    fn write_usize(&mut self, v: usize) {
        self.write_u64(v as u64);
    }
}

/// The voxel of a point: `floor(p / edge)` per axis.
pub fn voxel_of(p: &Vector3<f64>, edge: f64) -> [i64; 3] {
    [p.x, p.y, p.z].map(|v| (v / edge).floor() as i64)
}

/// Sizes of the 26-connected components of a voxel set (voxels sharing a face, an edge or a
/// corner are connected), largest first.
pub fn components(voxels: &VoxelSet) -> Vec<usize> {
    let mut seen = VoxelSet::with_capacity_and_hasher(voxels.len(), Default::default());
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

    fn set(v: &[[i64; 3]]) -> VoxelSet {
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
        assert!(components(&VoxelSet::default()).is_empty());
    }

    #[test]
    fn voxel_index_floors_negative_coordinates() {
        let p = Vector3::new(-0.001, 0.0, 0.0399);
        assert_eq!(voxel_of(&p, 0.02), [-1, 0, 1]);
    }
}
