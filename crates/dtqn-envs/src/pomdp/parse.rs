//! A parser for Cassandra's `.pomdp` format, with gym-pomdps' `reset` extension.
//!
//! Supported: `discount`, `values`, `states`/`actions`/`observations` (a count or names),
//! `start` (a probability vector, `uniform`, one state, `include:`/`exclude:` lists),
//! and `T`, `O`, `R` entries in their single-entry, row and matrix forms with `*` wildcards,
//! `uniform` and `identity`. `T: a : s reset` marks the pair `(s, a)` terminal: its next state is
//! drawn from the start distribution. Later entries override earlier ones.

use std::fmt;

/// A parse or validation error, naming the line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("line {line}: {message}")]
pub struct ParseError {
    /// 1-based line of the offending entry.
    pub line: usize,
    /// What is wrong.
    pub message: String,
}

/// A parsed POMDP with dense tables.
#[derive(Clone, Debug, PartialEq)]
pub struct PomdpModel {
    /// Discount factor from the file.
    pub discount: f64,
    /// State names (indices as strings when the file gave a count).
    pub states: Vec<String>,
    /// Action names.
    pub actions: Vec<String>,
    /// Observation names.
    pub observations: Vec<String>,
    /// Start distribution over states.
    pub start: Vec<f64>,
    /// `t[(a * S + s) * S + s2]`: probability of `s2` after `a` in `s`.
    pub t: Vec<f64>,
    /// `o[(a * S + s2) * O + o]`: probability of observing `o` after `a` led to `s2`.
    pub o: Vec<f64>,
    /// `r[((a * S + s) * S + s2) * O + o]`: reward.
    pub r: Vec<f64>,
    /// `reset[s * A + a]`: the step from `s` with `a` ends the episode.
    pub reset: Vec<bool>,
}

impl PomdpModel {
    /// Number of states.
    pub fn n_states(&self) -> usize {
        self.states.len()
    }
    /// Number of actions.
    pub fn n_actions(&self) -> usize {
        self.actions.len()
    }
    /// Number of observations in the file.
    pub fn n_observations(&self) -> usize {
        self.observations.len()
    }
    /// `T(s2 | s, a)`.
    pub fn transition(&self, s: usize, a: usize, s2: usize) -> f64 {
        let n = self.n_states();
        self.t[(a * n + s) * n + s2]
    }
    /// The distribution of the next state from `(s, a)`: the start distribution on reset pairs.
    pub fn next_state_row(&self, s: usize, a: usize) -> &[f64] {
        let n = self.n_states();
        if self.is_reset(s, a) {
            &self.start
        } else {
            &self.t[(a * n + s) * n..(a * n + s + 1) * n]
        }
    }
    /// `O(o | a, s2)` as a row over observations.
    pub fn observation_row(&self, a: usize, s2: usize) -> &[f64] {
        let (n, m) = (self.n_states(), self.n_observations());
        &self.o[(a * n + s2) * m..(a * n + s2 + 1) * m]
    }
    /// `R(s, a, s2, o)`.
    pub fn reward(&self, s: usize, a: usize, s2: usize, o: usize) -> f64 {
        let (n, m) = (self.n_states(), self.n_observations());
        self.r[((a * n + s) * n + s2) * m + o]
    }
    /// Whether the step from `s` with `a` ends the episode.
    pub fn is_reset(&self, s: usize, a: usize) -> bool {
        self.reset[s * self.n_actions() + a]
    }

    /// Writes the model back in the `.pomdp` format (every nonzero entry listed), so that
    /// parsing the output gives the same model.
    pub fn to_pomdp_string(&self) -> String {
        use fmt::Write;
        let (n, na, m) = (self.n_states(), self.n_actions(), self.n_observations());
        let mut out = String::new();
        let _ = writeln!(out, "discount: {:?}\nvalues: reward", self.discount);
        let _ = writeln!(out, "states: {}", self.states.join(" "));
        let _ = writeln!(out, "actions: {}", self.actions.join(" "));
        let _ = writeln!(out, "observations: {}", self.observations.join(" "));
        let start: Vec<String> = self.start.iter().map(|p| format!("{p:?}")).collect();
        let _ = writeln!(out, "start: {}", start.join(" "));
        for a in 0..na {
            for s in 0..n {
                if self.is_reset(s, a) {
                    let _ = writeln!(out, "T: {a} : {s} reset");
                    continue;
                }
                let row: Vec<String> =
                    (0..n).map(|s2| format!("{:?}", self.transition(s, a, s2))).collect();
                let _ = writeln!(out, "T: {a} : {s}\n{}", row.join(" "));
            }
            for s2 in 0..n {
                let row: Vec<String> =
                    self.observation_row(a, s2).iter().map(|p| format!("{p:?}")).collect();
                let _ = writeln!(out, "O: {a} : {s2}\n{}", row.join(" "));
            }
            for s in 0..n {
                for s2 in 0..n {
                    for o in 0..m {
                        let r = self.reward(s, a, s2, o);
                        if r != 0.0 {
                            let _ = writeln!(out, "R: {a} : {s} : {s2} : {o} {r:?}");
                        }
                    }
                }
            }
        }
        out
    }
}

#[derive(Clone, Debug, PartialEq)]
enum Tok {
    Word(String),
    Colon,
}

struct Lexer {
    toks: Vec<(Tok, usize)>,
    pos: usize,
}

impl Lexer {
    fn new(text: &str) -> Self {
        let mut toks = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let line = line.split('#').next().unwrap_or("");
            for part in line.split_whitespace() {
                let mut rest = part;
                while !rest.is_empty() {
                    if let Some(stripped) = rest.strip_prefix(':') {
                        toks.push((Tok::Colon, i + 1));
                        rest = stripped;
                    } else {
                        let end = rest.find(':').unwrap_or(rest.len());
                        toks.push((Tok::Word(rest[..end].to_string()), i + 1));
                        rest = &rest[end..];
                    }
                }
            }
        }
        Self { toks, pos: 0 }
    }

    fn peek(&self) -> Option<&Tok> {
        self.toks.get(self.pos).map(|(t, _)| t)
    }

    fn peek_at(&self, k: usize) -> Option<&Tok> {
        self.toks.get(self.pos + k).map(|(t, _)| t)
    }

    fn line(&self) -> usize {
        self.toks.get(self.pos).or_else(|| self.toks.last()).map_or(1, |(_, l)| *l)
    }

    fn err<T>(&self, message: impl Into<String>) -> Result<T, ParseError> {
        Err(ParseError { line: self.line(), message: message.into() })
    }

    fn word(&mut self) -> Result<String, ParseError> {
        match self.toks.get(self.pos) {
            Some((Tok::Word(w), _)) => {
                self.pos += 1;
                Ok(w.clone())
            }
            Some((Tok::Colon, _)) => self.err("expected a value, found `:`"),
            None => self.err("unexpected end of file"),
        }
    }

    fn colon(&mut self) -> Result<(), ParseError> {
        match self.peek() {
            Some(Tok::Colon) => {
                self.pos += 1;
                Ok(())
            }
            _ => self.err("expected `:`"),
        }
    }

    fn eat_colon(&mut self) -> bool {
        if self.peek() == Some(&Tok::Colon) {
            self.pos += 1;
            true
        } else {
            false
        }
    }

    fn number(&mut self) -> Result<f64, ParseError> {
        let w = self.word()?;
        match w.parse::<f64>() {
            Ok(x) if x.is_finite() => Ok(x),
            _ => {
                self.pos -= 1;
                self.err(format!("expected a number, found `{w}`"))
            }
        }
    }

    /// Whether the next token starts a new top-level entry.
    fn at_entry_start(&self) -> bool {
        match (self.peek(), self.peek_at(1)) {
            (Some(Tok::Word(w)), Some(Tok::Colon)) => matches!(
                w.as_str(),
                "discount"
                    | "values"
                    | "states"
                    | "actions"
                    | "observations"
                    | "start"
                    | "T"
                    | "O"
                    | "R"
            ),
            (Some(Tok::Word(w)), Some(Tok::Word(w2))) => {
                w == "start" && (w2 == "include" || w2 == "exclude")
            }
            _ => false,
        }
    }
}

fn names_or_count(lx: &mut Lexer, what: &str) -> Result<Vec<String>, ParseError> {
    let mut names = Vec::new();
    while lx.peek().is_some() && !lx.at_entry_start() {
        names.push(lx.word()?);
    }
    match names.as_slice() {
        [] => lx.err(format!("`{what}` needs a count or a list of names")),
        [one] if one.chars().all(|c| c.is_ascii_digit()) => {
            let n =
                one.parse::<usize>().ok().filter(|&n| n <= MAX_ITEMS).ok_or(()).or_else(|()| {
                    lx.err(format!("`{what}: {one}` is more than {MAX_ITEMS} {what}"))
                })?;
            if n == 0 {
                return lx.err(format!("`{what}` must not be empty"));
            }
            Ok((0..n).map(|i| i.to_string()).collect())
        }
        many if many.len() > MAX_ITEMS => {
            lx.err(format!("`{what}` lists {} names, more than {MAX_ITEMS}", many.len()))
        }
        _ => Ok(names),
    }
}

/// The most states, actions or observations a file may declare.
const MAX_ITEMS: usize = 100_000;
/// The most bytes the transition, observation and reward tables may take (2 GiB).
const MAX_TABLE_BYTES: u128 = 2 << 30;

/// Resolves a name, an index or `*` to the list of indices it denotes.
fn resolve(lx: &Lexer, tok: &str, names: &[String], what: &str) -> Result<Vec<usize>, ParseError> {
    if tok == "*" {
        return Ok((0..names.len()).collect());
    }
    if let Some(i) = names.iter().position(|n| n == tok) {
        return Ok(vec![i]);
    }
    match tok.parse::<usize>() {
        Ok(i) if i < names.len() => Ok(vec![i]),
        _ => lx.err(format!("unknown {what} `{tok}`")),
    }
}

fn numbers(lx: &mut Lexer, n: usize) -> Result<Vec<f64>, ParseError> {
    (0..n).map(|_| lx.number()).collect()
}

/// Parses a `.pomdp` text.
pub fn parse_pomdp(text: &str) -> Result<PomdpModel, ParseError> {
    let mut lx = Lexer::new(text);
    let mut discount = None;
    let mut states: Option<Vec<String>> = None;
    let mut actions: Option<Vec<String>> = None;
    let mut observations: Option<Vec<String>> = None;
    let mut start: Option<Vec<f64>> = None;
    let mut t: Vec<f64> = Vec::new();
    let mut o: Vec<f64> = Vec::new();
    let mut r: Vec<f64> = Vec::new();
    let mut reset: Vec<bool> = Vec::new();
    // Line that last set each T row / O row, for error messages.
    let mut t_line: Vec<usize> = Vec::new();
    let mut o_line: Vec<usize> = Vec::new();
    let mut tables_ready = false;

    while lx.peek().is_some() {
        let line = lx.line();
        let key = lx.word()?;
        if key == "start"
            && matches!(lx.peek(), Some(Tok::Word(w)) if w == "include" || w == "exclude")
        {
            let mode = lx.word()?;
            lx.colon()?;
            let Some(st) = states.as_ref() else { return lx.err("`start` before `states`") };
            let mut listed = vec![false; st.len()];
            while lx.peek().is_some() && !lx.at_entry_start() {
                let w = lx.word()?;
                for i in resolve(&lx, &w, st, "state")? {
                    listed[i] = true;
                }
            }
            let keep: Vec<bool> =
                listed.iter().map(|&l| if mode == "include" { l } else { !l }).collect();
            let k = keep.iter().filter(|&&x| x).count();
            if k == 0 {
                return Err(ParseError { line, message: "start distribution is empty".into() });
            }
            start = Some(keep.iter().map(|&x| if x { 1.0 / k as f64 } else { 0.0 }).collect());
            continue;
        }
        lx.colon()?;
        match key.as_str() {
            "discount" => {
                let d = lx.number()?;
                if !(0.0..=1.0).contains(&d) {
                    return lx.err(format!("`discount: {d}` must be in [0, 1]"));
                }
                discount = Some(d);
            }
            "values" => {
                let v = lx.word()?;
                if v != "reward" {
                    return Err(ParseError {
                        line,
                        message: format!("only `values: reward` is supported, found `{v}`"),
                    });
                }
            }
            "states" => states = Some(names_or_count(&mut lx, "states")?),
            "actions" => actions = Some(names_or_count(&mut lx, "actions")?),
            "observations" => observations = Some(names_or_count(&mut lx, "observations")?),
            "start" => {
                let Some(st) = states.as_ref() else { return lx.err("`start` before `states`") };
                let n = st.len();
                let first = match lx.peek() {
                    Some(Tok::Word(w)) => w.clone(),
                    _ => return lx.err("`start` needs a value"),
                };
                if first == "uniform" {
                    lx.word()?;
                    start = Some(vec![1.0 / n as f64; n]);
                } else if first.parse::<f64>().is_ok()
                    && (first.contains('.') || n == 1 || {
                        // A lone integer names a state; a vector has n numbers.
                        let mut k = 0;
                        while let Some(Tok::Word(w)) = lx.peek_at(k) {
                            if w.parse::<f64>().is_err() {
                                break;
                            }
                            k += 1;
                        }
                        k >= n
                    })
                {
                    start = Some(numbers(&mut lx, n)?);
                } else {
                    let w = lx.word()?;
                    let idx = resolve(&lx, &w, st, "state")?;
                    let mut v = vec![0.0; n];
                    v[idx[0]] = 1.0;
                    start = Some(v);
                }
            }
            "T" | "O" | "R" => {
                let (Some(st), Some(ac), Some(ob)) = (&states, &actions, &observations) else {
                    return lx.err(
                        "`T`/`O`/`R` entries need `states`, `actions` and `observations` first",
                    );
                };
                let (n, na, m) = (st.len(), ac.len(), ob.len());
                if !tables_ready {
                    let (n128, na128, m128) = (n as u128, na as u128, m as u128);
                    let bytes = 8 * na128 * n128 * (n128 + m128 + n128 * m128) + 17 * na128 * n128;
                    if bytes > MAX_TABLE_BYTES {
                        return lx.err(format!(
                            "{n} states, {na} actions and {m} observations need about {:.1} GB of \
                             tables (T, O and R), more than the {} GB allowed",
                            bytes as f64 / 1e9,
                            MAX_TABLE_BYTES as f64 / 1e9
                        ));
                    }
                    t = vec![0.0; na * n * n];
                    o = vec![0.0; na * n * m];
                    r = vec![0.0; na * n * n * m];
                    reset = vec![false; n * na];
                    t_line = vec![0; na * n];
                    o_line = vec![0; na * n];
                    tables_ready = true;
                }
                let w = lx.word()?;
                let a_idx = resolve(&lx, &w, ac, "action")?;
                match key.as_str() {
                    "T" => {
                        if !lx.eat_colon() {
                            // T: a  then matrix | uniform | identity
                            let w = match lx.peek() {
                                Some(Tok::Word(w)) => w.clone(),
                                _ => return lx.err("expected a matrix, `uniform` or `identity`"),
                            };
                            let mat: Vec<f64> = match w.as_str() {
                                "uniform" => {
                                    lx.word()?;
                                    vec![1.0 / n as f64; n * n]
                                }
                                "identity" => {
                                    lx.word()?;
                                    (0..n * n)
                                        .map(|i| f64::from(u8::from(i / n == i % n)))
                                        .collect()
                                }
                                _ => numbers(&mut lx, n * n)?,
                            };
                            for &a in &a_idx {
                                t[a * n * n..(a + 1) * n * n].copy_from_slice(&mat);
                                for s in 0..n {
                                    t_line[a * n + s] = line;
                                    reset[s * na + a] = false;
                                }
                            }
                            continue;
                        }
                        let w = lx.word()?;
                        let s_idx = resolve(&lx, &w, st, "state")?;
                        if !lx.eat_colon() {
                            // T: a : s  then row | uniform | reset
                            let w = match lx.peek() {
                                Some(Tok::Word(w)) => w.clone(),
                                _ => return lx.err("expected a row, `uniform` or `reset`"),
                            };
                            let is_reset = w == "reset";
                            let row: Vec<f64> = match w.as_str() {
                                "uniform" => {
                                    lx.word()?;
                                    vec![1.0 / n as f64; n]
                                }
                                "reset" => {
                                    lx.word()?;
                                    vec![0.0; n]
                                }
                                _ => numbers(&mut lx, n)?,
                            };
                            for &a in &a_idx {
                                for &s in &s_idx {
                                    reset[s * na + a] = is_reset;
                                    t_line[a * n + s] = line;
                                    if !is_reset {
                                        t[(a * n + s) * n..(a * n + s + 1) * n]
                                            .copy_from_slice(&row);
                                    }
                                }
                            }
                            continue;
                        }
                        let w = lx.word()?;
                        let s2_idx = resolve(&lx, &w, st, "state")?;
                        let p = lx.number()?;
                        for &a in &a_idx {
                            for &s in &s_idx {
                                t_line[a * n + s] = line;
                                for &s2 in &s2_idx {
                                    t[(a * n + s) * n + s2] = p;
                                }
                            }
                        }
                    }
                    "O" => {
                        if !lx.eat_colon() {
                            let mat: Vec<f64> = if matches!(lx.peek(), Some(Tok::Word(w)) if w == "uniform")
                            {
                                lx.word()?;
                                vec![1.0 / m as f64; n * m]
                            } else {
                                numbers(&mut lx, n * m)?
                            };
                            for &a in &a_idx {
                                o[a * n * m..(a + 1) * n * m].copy_from_slice(&mat);
                                for s2 in 0..n {
                                    o_line[a * n + s2] = line;
                                }
                            }
                            continue;
                        }
                        let w = lx.word()?;
                        let s2_idx = resolve(&lx, &w, st, "state")?;
                        if !lx.eat_colon() {
                            let row: Vec<f64> = if matches!(lx.peek(), Some(Tok::Word(w)) if w == "uniform")
                            {
                                lx.word()?;
                                vec![1.0 / m as f64; m]
                            } else {
                                numbers(&mut lx, m)?
                            };
                            for &a in &a_idx {
                                for &s2 in &s2_idx {
                                    o_line[a * n + s2] = line;
                                    o[(a * n + s2) * m..(a * n + s2 + 1) * m].copy_from_slice(&row);
                                }
                            }
                            continue;
                        }
                        let w = lx.word()?;
                        let o_idx = resolve(&lx, &w, ob, "observation")?;
                        let p = lx.number()?;
                        for &a in &a_idx {
                            for &s2 in &s2_idx {
                                o_line[a * n + s2] = line;
                                for &oi in &o_idx {
                                    o[(a * n + s2) * m + oi] = p;
                                }
                            }
                        }
                    }
                    _ => {
                        // R: a : s : s2 : o  value   (row / matrix forms for the trailing parts)
                        lx.colon()?;
                        let w = lx.word()?;
                        let s_idx = resolve(&lx, &w, st, "state")?;
                        let set = |s2s: &[usize], os: &[usize], v: f64, r: &mut Vec<f64>| {
                            for &a in &a_idx {
                                for &s in &s_idx {
                                    for &s2 in s2s {
                                        for &oi in os {
                                            r[((a * n + s) * n + s2) * m + oi] = v;
                                        }
                                    }
                                }
                            }
                        };
                        if !lx.eat_colon() {
                            let mat = numbers(&mut lx, n * m)?;
                            for s2 in 0..n {
                                for oi in 0..m {
                                    set(&[s2], &[oi], mat[s2 * m + oi], &mut r);
                                }
                            }
                            continue;
                        }
                        let w = lx.word()?;
                        let s2_idx = resolve(&lx, &w, st, "state")?;
                        if !lx.eat_colon() {
                            let row = numbers(&mut lx, m)?;
                            for (oi, &v) in row.iter().enumerate() {
                                set(&s2_idx, &[oi], v, &mut r);
                            }
                            continue;
                        }
                        let w = lx.word()?;
                        let o_idx = resolve(&lx, &w, ob, "observation")?;
                        let v = lx.number()?;
                        set(&s2_idx, &o_idx, v, &mut r);
                    }
                }
            }
            other => {
                return Err(ParseError { line, message: format!("unknown entry `{other}`") });
            }
        }
    }

    let missing = |what: &str| ParseError { line: lx.line(), message: format!("missing `{what}`") };
    let states = states.ok_or_else(|| missing("states"))?;
    let actions = actions.ok_or_else(|| missing("actions"))?;
    let observations = observations.ok_or_else(|| missing("observations"))?;
    let discount = discount.ok_or_else(|| missing("discount"))?;
    let (n, na, m) = (states.len(), actions.len(), observations.len());
    let start = start.unwrap_or_else(|| vec![1.0 / n as f64; n]);
    if !tables_ready {
        return Err(missing("T"));
    }
    let check = |row: &[f64], line: usize, what: String| -> Result<(), ParseError> {
        if row.iter().any(|&p| !(0.0..=1.0 + 1e-9).contains(&p)) {
            return Err(ParseError {
                line,
                message: format!("{what} has a probability outside [0, 1]"),
            });
        }
        let sum: f64 = row.iter().sum();
        if (sum - 1.0).abs() > 1e-4 {
            return Err(ParseError { line, message: format!("{what} sums to {sum}, not 1") });
        }
        Ok(())
    };
    check(&start, 1, "the start distribution".into())?;
    for a in 0..na {
        for s in 0..n {
            if !reset[s * na + a] {
                let row = &t[(a * n + s) * n..(a * n + s + 1) * n];
                check(row, t_line[a * n + s].max(1), format!("T row for action {a}, state {s}"))?;
            }
            let row = &o[(a * n + s) * m..(a * n + s + 1) * m];
            check(row, o_line[a * n + s].max(1), format!("O row for action {a}, state {s}"))?;
        }
    }
    Ok(PomdpModel { discount, states, actions, observations, start, t, o, r, reset })
}
