//! Arrays of exactly the length a key needs. serde reads a fixed-size array
//! or a tuple by taking the first elements it needs, so
//! `envelope_x_um = [0, 1, 2]` would pass as `[0, 1]` with the `2` lost;
//! these read the whole array and refuse any other length, naming it.

use serde::de::{Deserialize, Deserializer, Error};

/// An array of exactly `N` values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Exact<T, const N: usize>(pub(super) [T; N]);

impl<'de, T: Deserialize<'de>, const N: usize> Deserialize<'de> for Exact<T, N> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let all = Vec::<T>::deserialize(d)?;
        let n = all.len();
        let want = format!("an array of exactly {N} values");
        all.try_into()
            .map(Exact)
            .map_err(|_| D::Error::invalid_length(n, &want.as_str()))
    }
}

/// `deserialize_with` for `[T; N]`.
pub(super) fn array<'de, D, T, const N: usize>(d: D) -> Result<[T; N], D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de>,
{
    Exact::<T, N>::deserialize(d).map(|e| e.0)
}

/// `deserialize_with` for a `(low, high)` pair written as a two-element array.
pub(super) fn pair<'de, D: Deserializer<'de>>(d: D) -> Result<(f64, f64), D::Error> {
    array::<D, f64, 2>(d).map(|[a, b]| (a, b))
}

/// `deserialize_with` for a list of `[x, y]` points, each of exactly two values.
pub(super) fn points<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Vec<[f64; 2]>>, D::Error> {
    let rows = Vec::<Exact<f64, 2>>::deserialize(d)?;
    Ok(Some(rows.into_iter().map(|r| r.0).collect()))
}

/// `deserialize_with` for a 2x2 matrix written as two rows of two.
pub(super) fn matrix2<'de, D: Deserializer<'de>>(d: D) -> Result<[[f64; 2]; 2], D::Error> {
    array::<D, Exact<f64, 2>, 2>(d).map(|rows| rows.map(|r| r.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize)]
    struct T {
        #[serde(deserialize_with = "array")]
        three: [i8; 3],
        #[serde(deserialize_with = "pair")]
        two: (f64, f64),
        #[serde(deserialize_with = "matrix2")]
        m: [[f64; 2]; 2],
    }

    fn parse(text: &str) -> Result<T, String> {
        toml::from_str(text).map_err(|e| e.message().to_string())
    }

    #[test]
    fn only_the_exact_length_is_taken() {
        let t = parse("three = [1, -1, 1]\ntwo = [0.5, 2]\nm = [[1, 0], [0, 1]]\n").expect("exact");
        assert_eq!(
            (t.three, t.two, t.m),
            ([1, -1, 1], (0.5, 2.0), [[1.0, 0.0], [0.0, 1.0]])
        );
        for (bad, n, want) in [
            (
                "three = [1, -1, 1, 1]\ntwo = [0, 1]\nm = [[1, 0], [0, 1]]\n",
                4,
                3,
            ),
            ("three = [1, 1]\ntwo = [0, 1]\nm = [[1, 0], [0, 1]]\n", 2, 3),
            ("three = [1, 1, 1]\ntwo = [0, 1, 2]\nm = [[1, 0], [0, 1]]\n", 3, 2),
            ("three = [1, 1, 1]\ntwo = [0, 1]\nm = [[1, 0, 5], [0, 1]]\n", 3, 2),
            (
                "three = [1, 1, 1]\ntwo = [0, 1]\nm = [[1, 0], [0, 1], [1, 1]]\n",
                3,
                2,
            ),
        ] {
            let err = parse(bad).expect_err(bad);
            assert_eq!(
                err,
                format!("invalid length {n}, expected an array of exactly {want} values"),
                "{bad}"
            );
        }
    }
}
