//! A calibration check an installation engineer can look at: the camera's points over the
//! tank, seen from the front (x–y) and from above (x–z), as an image.
use glam::Vec3;
use noctiluca_engine::scene::Tank;

/// An RGBA image `width × height` (two views side by side): the tank's outline in grey,
/// the points in cyan, touched regions' centroids as white crosses.
pub fn calibration_image(
    tank: &Tank,
    points: &[Vec3],
    centroids: &[Vec3],
    width: u32,
    height: u32,
) -> Vec<u8> {
    let (w, h) = (width as usize, height as usize);
    let mut img = vec![0u8; w * h * 4];
    for px in img.chunks_exact_mut(4) {
        px[3] = 255;
    }
    let half = w / 2;
    let size = tank.size();
    // Each view: tank extent mapped into its half with a margin, same scale on both axes.
    let views = [(0usize, 1usize), (0usize, 2usize)];
    for (vi, (ax, ay)) in views.iter().enumerate() {
        let x0 = vi * half;
        let margin = 10.0;
        let sx = (half as f32 - 2.0 * margin) / size[*ax];
        let sy = (h as f32 - 2.0 * margin) / size[*ay];
        let s = sx.min(sy);
        let map = |p: Vec3| -> (i64, i64) {
            let u = x0 as f32 + margin + (p[*ax] - tank.min[*ax]) * s;
            // Up is up in the front view; in the top view z grows downwards.
            let v = if *ay == 1 {
                h as f32 - margin - (p[*ay] - tank.min[*ay]) * s
            } else {
                margin + (p[*ay] - tank.min[*ay]) * s
            };
            (u as i64, v as i64)
        };
        let put = |x: i64, y: i64, c: [u8; 3], img: &mut Vec<u8>| {
            if x >= x0 as i64 && (x as usize) < x0 + half && y >= 0 && (y as usize) < h {
                let i = (y as usize * w + x as usize) * 4;
                img[i..i + 3].copy_from_slice(&c);
            }
        };
        let (a, b) = (map(tank.min), map(tank.max));
        for x in a.0.min(b.0)..=a.0.max(b.0) {
            put(x, a.1, [90; 3], &mut img);
            put(x, b.1, [90; 3], &mut img);
        }
        for y in a.1.min(b.1)..=a.1.max(b.1) {
            put(a.0, y, [90; 3], &mut img);
            put(b.0, y, [90; 3], &mut img);
        }
        for &p in points {
            let (x, y) = map(p);
            put(x, y, [40, 220, 255], &mut img);
        }
        for &c in centroids {
            let (x, y) = map(c);
            for d in -4..=4 {
                put(x + d, y, [255; 3], &mut img);
                put(x, y + d, [255; 3], &mut img);
            }
        }
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_land_where_the_tank_says() {
        let tank = Tank::new(Vec3::ZERO, Vec3::new(1.0, 1.0, 1.0));
        let img = calibration_image(&tank, &[Vec3::new(0.5, 0.5, 0.5)], &[], 200, 100);
        let cyan =
            |x: usize, y: usize| img[(y * 200 + x) * 4..(y * 200 + x) * 4 + 3] == [40, 220, 255];
        // Front view: 80 px for 1 m from a 10 px margin, centre at (50, 50).
        assert!(cyan(50, 50));
        assert!(cyan(150, 50), "top view");
        let lit = img.chunks(4).filter(|p| p[0] == 40).count();
        assert_eq!(lit, 2);
    }
}
