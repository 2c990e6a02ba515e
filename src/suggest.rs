//! "Did you mean" for a misspelt key: the known name nearest by edit
//! distance, when it is near enough to be the one meant.

/// The candidate within two edits of `word` (one for words of four letters
/// or fewer), the nearest first; case differences count as no edit, and
/// break ties (`Camara` is `Camera` rather than `camera`).
pub fn closest<'a>(word: &str, candidates: &[&'a str]) -> Option<&'a str> {
    let allowed = if word.chars().count() <= 4 { 1 } else { 2 };
    candidates
        .iter()
        .map(|c| {
            let folded = distance(&word.to_lowercase(), &c.to_lowercase());
            ((folded, distance(word, c)), *c)
        })
        .filter(|((d, _), _)| *d <= allowed)
        .min_by_key(|(d, _)| *d)
        .map(|(_, c)| c)
}

/// " (did you mean `x`?)" or nothing.
pub fn did_you_mean(word: &str, candidates: &[&str]) -> String {
    closest(word, candidates)
        .map(|c| format!(" (did you mean `{c}`?)"))
        .unwrap_or_default()
}

/// Optimal string alignment distance: insertions, deletions, substitutions
/// and swaps of two neighbours (the commonest typo) each cost one.
fn distance(a: &str, b: &str) -> usize {
    let (a, b): (Vec<char>, Vec<char>) = (a.chars().collect(), b.chars().collect());
    let mut d = vec![vec![0usize; b.len() + 1]; a.len() + 1];
    for (i, row) in d.iter_mut().enumerate() {
        row[0] = i;
    }
    for (j, cell) in d[0].iter_mut().enumerate() {
        *cell = j;
    }
    for i in 1..=a.len() {
        for j in 1..=b.len() {
            let cost = usize::from(a[i - 1] != b[j - 1]);
            d[i][j] = (d[i - 1][j] + 1)
                .min(d[i][j - 1] + 1)
                .min(d[i - 1][j - 1] + cost);
            if i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1] {
                d[i][j] = d[i][j].min(d[i - 2][j - 2] + 1);
            }
        }
    }
    d[a.len()][b.len()]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn typos_find_their_key_and_strangers_find_none() {
        let keys = [
            "camera",
            "shapes",
            "materials",
            "lights",
            "environment",
            "render",
        ];
        assert_eq!(closest("camra", &keys), Some("camera"));
        assert_eq!(closest("shpaes", &keys), Some("shapes"));
        assert_eq!(closest("Materials", &keys), Some("materials"));
        assert_eq!(closest("Camara", &["camera", "Camera"]), Some("Camera"));
        assert_eq!(closest("enviroment", &keys), Some("environment"));
        assert_eq!(closest("scene", &keys), None);
        assert_eq!(closest("spp", &["spp", "seed"]), Some("spp"));
        assert_eq!(closest("sed", &["spp", "seed"]), Some("seed"));
        assert_eq!(closest("xyz", &["spp", "seed"]), None);
        assert_eq!(did_you_mean("camra", &keys), " (did you mean `camera`?)");
        assert_eq!(did_you_mean("zzz", &keys), "");
    }
}
