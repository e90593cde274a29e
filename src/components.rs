//! Connected pieces of a triangle soup: triangles that share a vertex position (the
//! same three floats, bit for bit) belong to one piece, and so, transitively, does
//! everything joined to them. A box of six quads is one piece; a wall standing on a
//! floor it does not share vertices with (a T-junction, or a separate object in the
//! OBJ) is a piece of its own.
//!
//! The point hierarchy keeps pieces apart where few meet ([`crate::parting`]). Union–find
//! with path halving over a sorted list of the vertex keys: O(n log n), deterministic.

use glam::Vec3;

/// The piece of every triangle, numbered 0, 1, … in the order of each piece's first
/// triangle.
pub fn triangle_components(positions: &[[Vec3; 3]]) -> Vec<u32> {
    let n = positions.len();
    let mut parent: Vec<u32> = (0..n as u32).collect();
    fn find(parent: &mut [u32], mut i: u32) -> u32 {
        while parent[i as usize] != i {
            let up = parent[parent[i as usize] as usize];
            parent[i as usize] = up;
            i = up;
        }
        i
    }
    // -0.0 and 0.0 are one position.
    let bits = |v: Vec3| (v + Vec3::ZERO).to_array().map(f32::to_bits);
    let mut vertices: Vec<([u32; 3], u32)> =
        positions.iter().enumerate().flat_map(|(t, tri)| tri.iter().map(move |&v| (bits(v), t as u32))).collect();
    vertices.sort_unstable();
    for pair in vertices.windows(2) {
        if pair[0].0 == pair[1].0 {
            let (a, b) = (find(&mut parent, pair[0].1), find(&mut parent, pair[1].1));
            // The smaller root wins, so that the result does not depend on the order of unions.
            let (lo, hi) = if a < b { (a, b) } else { (b, a) };
            parent[hi as usize] = lo;
        }
    }
    let mut number = vec![u32::MAX; n];
    let mut next = 0;
    (0..n as u32)
        .map(|t| {
            let root = find(&mut parent, t) as usize;
            if number[root] == u32::MAX {
                number[root] = next;
                next += 1;
            }
            number[root]
        })
        .collect()
}

/// How many pieces [`triangle_components`] found: its numbers are dense from 0.
pub fn piece_count(triangle_piece: &[u32]) -> usize {
    triangle_piece.iter().max().map_or(0, |&p| p as usize + 1)
}

/// Each surfel's piece, from the piece of each triangle and the triangle each surfel
/// lies on; None if a surfel names a triangle that is not there.
pub fn surfel_pieces(triangle_piece: &[u32], surfel_triangle: &[u32]) -> Option<Vec<u32>> {
    surfel_triangle.iter().map(|&t| triangle_piece.get(t as usize).copied()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shared_vertices_join_triangles_and_touching_ones_without_them_stay_apart() {
        let v = |x: f32, y: f32, z: f32| Vec3::new(x, y, z);
        let tris = [
            // A quad of two triangles.
            [v(0.0, 0.0, 0.0), v(1.0, 0.0, 0.0), v(1.0, 1.0, 0.0)],
            [v(0.0, 0.0, 0.0), v(1.0, 1.0, 0.0), v(0.0, 1.0, 0.0)],
            // A triangle standing on the quad's edge midpoint: touching, no shared vertex.
            [v(0.5, 0.0, 0.0), v(0.5, 0.0, 1.0), v(0.5, 1.0, 1.0)],
            // Joined to the first quad through -0.0 at its origin.
            [v(-0.0, 0.0, -0.0), v(-1.0, 0.0, 0.0), v(-1.0, 1.0, 0.0)],
            // Joined to the standing triangle only through the next one.
            [v(3.0, 3.0, 3.0), v(4.0, 3.0, 3.0), v(4.0, 4.0, 3.0)],
            [v(4.0, 4.0, 3.0), v(0.5, 1.0, 1.0), v(9.0, 9.0, 9.0)],
        ];
        assert_eq!(triangle_components(&tris), vec![0, 0, 1, 0, 1, 1]);
        assert_eq!(piece_count(&triangle_components(&tris)), 2);
        assert!(triangle_components(&[]).is_empty());
        assert_eq!(piece_count(&[]), 0);
        assert_eq!(surfel_pieces(&[0, 0, 1], &[2, 0, 1]), Some(vec![1, 0, 0]));
        assert_eq!(surfel_pieces(&[0, 0, 1], &[3]), None);
    }
}
