//! Mutation schemata at the expression: rewrites one source file so that each of
//! cargo-mutants' mutants in it is switched on at run time by
//! `crate::mutant_switch::active()` (`EXCAVATOR_DYN_MUTANT`), and nothing else changes
//! while the switch is 0. Driven by `ci/mutants_schemata.py`, which explains the method.
//!
//! Each mutated node is rewritten once, whatever the number of its mutants, and its
//! operands appear once (nested mutants nest their rewrites), so the code grows with the
//! number of mutants, not with their product:
//!
//! | mutant | rewrite |
//! |---|---|
//! | `a + b` → `a - b` | `(match ((a), (b)) { (l, r) => match active() { 17 => l - r, _ => l + r } })` |
//! | `a < b` → `a >= b` | the same over `(&(a), &(b))` and `*l >= *r` (no operand is moved) |
//! | `a && b` → `a \|\| b` | `({ let and = (active() == 17) != true; if (a) != and { !and } else { b } })` (both still short-circuit) |
//! | `a += b` → `a -= b` | `({ let r = (b); match active() { 17 => { a -= r; } _ => { a += r; } } })` |
//! | delete `-` in `-a` | `(match (a) { v => match active() { 17 => v, _ => -v } })` |
//! | `f` returns `X` | `match active() { 17 => return (X), _ => {} }` before the body's first statement |
//! | delete a match arm | a guard `if active() != 17` (and'ed with the arm's own guard) |
//! | replace a guard with `true`/`false` | `(match active() { 17 => true, 18 => false, _ => (guard) })` |
//!
//! stdin: `{"text": source, "mutants": [{"id", "genre", "span", "replacement"}]}` (the
//! fields of `cargo mutants --list --json`, plus an id).
//! stdout: `{"text": rewritten, "edits": {"E<k>": [ids]}, "not_switchable": {"<id>": why}}`.
//! Every rewrite is wrapped in `/*<E<k>*/ … /*E<k>>*/` and each mutant's own code in
//! `/*<M<id>*/ … /*M<id>>*/`, so that a compile error's byte span names the mutants to drop.

use proc_macro2::LineColumn;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::io::Read;
use syn::spanned::Spanned;
use syn::visit::Visit;
use syn::{BinOp, Expr, UnOp};

const SWITCH: &str = "crate::mutant_switch::active()";

type Range = (usize, usize);

/// Line starts of the source, to turn (line, column in characters) into byte offsets.
struct Source<'a> {
    text: &'a str,
    starts: Vec<usize>,
}

impl<'a> Source<'a> {
    fn new(text: &'a str) -> Self {
        let mut starts = vec![0];
        starts.extend(text.match_indices('\n').map(|(i, _)| i + 1));
        Source { text, starts }
    }

    /// `line` 1-based, `column` 0-based in characters (proc-macro2's convention).
    fn offset(&self, lc: LineColumn) -> usize {
        let s = self.starts[lc.line - 1];
        let rest = &self.text[s..];
        s + rest
            .char_indices()
            .nth(lc.column)
            .map_or(rest.len(), |(i, _)| i)
    }

    fn range(&self, node: &impl Spanned) -> Range {
        let span = node.span();
        (self.offset(span.start()), self.offset(span.end()))
    }
}

/// The syntax a mutant can sit on, keyed by where cargo-mutants puts the mutant's span
/// start: the operator for binary and unary operators, the pattern for a match arm, the
/// guard for a guard.
enum Site {
    Binary {
        node: Range,
        lhs: Range,
        rhs: Range,
        op: String,
        has_let: bool,
    },
    Unary {
        node: Range,
        operand: Range,
        op: String,
    },
    Arm {
        pat_end: usize,
        guard: Option<Range>,
    },
}

struct Sites<'a> {
    src: &'a Source<'a>,
    at: BTreeMap<(usize, usize), Site>,
    /// A guard's start → the start of its arm's pattern.
    guard_of: BTreeMap<(usize, usize), (usize, usize)>,
}

fn key(lc: LineColumn) -> (usize, usize) {
    (lc.line, lc.column + 1) // cargo-mutants' columns are 1-based
}

/// `let` in an `&&` chain (`if let P = e && c`): such an operand cannot be moved into a
/// block.
fn has_let(e: &Expr) -> bool {
    match e {
        Expr::Let(_) => true,
        Expr::Binary(b) if matches!(b.op, BinOp::And(_)) => has_let(&b.left) || has_let(&b.right),
        _ => false,
    }
}

impl<'ast> Visit<'ast> for Sites<'_> {
    fn visit_expr_binary(&mut self, b: &'ast syn::ExprBinary) {
        let lhs = self.src.range(&b.left);
        let rhs = self.src.range(&b.right);
        let op = b.op.span();
        let text = self.src.text[self.src.range(&b.op).0..self.src.range(&b.op).1].to_string();
        self.at.insert(
            key(op.start()),
            Site::Binary {
                node: (lhs.0, rhs.1),
                lhs,
                rhs,
                op: text,
                has_let: has_let(&b.left) || has_let(&b.right),
            },
        );
        syn::visit::visit_expr_binary(self, b);
    }

    fn visit_expr_unary(&mut self, u: &'ast syn::ExprUnary) {
        let op = match u.op {
            UnOp::Neg(_) => "-",
            UnOp::Not(_) => "!",
            _ => "",
        };
        if !op.is_empty() {
            let operand = self.src.range(&u.expr);
            let start = self.src.range(&u.op).0;
            self.at.insert(
                key(u.op.span().start()),
                Site::Unary {
                    node: (start, operand.1),
                    operand,
                    op: op.into(),
                },
            );
        }
        syn::visit::visit_expr_unary(self, u);
    }

    fn visit_arm(&mut self, a: &'ast syn::Arm) {
        let pat = a.pat.span();
        let guard = a.guard.as_ref().map(|(_, g)| {
            self.guard_of
                .insert(key(g.span().start()), key(pat.start()));
            self.src.range(g)
        });
        self.at.insert(
            key(pat.start()),
            Site::Arm {
                pat_end: self.src.offset(pat.end()),
                guard,
            },
        );
        syn::visit::visit_arm(self, a);
    }
}

enum Kind {
    /// `+ - * / % & | ^ << >>`: (id, new operator).
    Arith(String, Vec<(u64, String)>),
    /// `== != < > <= >=`.
    Compare(String, Vec<(u64, String)>),
    /// `&&` (true) or `||` (false), switched to the other by one mutant.
    Logic(bool, u64),
    /// `+= -= …`.
    Assign(String, Vec<(u64, String)>),
    /// Delete the unary operator.
    Unary(String, Vec<u64>),
    /// A guard: replaced by a constant, or its arm deleted.
    Guard(Vec<(u64, String)>, Vec<u64>),
    /// Return a value before the body's first statement.
    Return(Vec<(u64, String)>),
    /// Delete an arm without a guard: give it one.
    ArmOff(Vec<u64>),
}

struct Edit {
    range: Range,
    holes: Vec<Range>,
    kind: Kind,
}

impl Edit {
    fn ids(&self) -> Vec<u64> {
        match &self.kind {
            Kind::Arith(_, a) | Kind::Compare(_, a) | Kind::Assign(_, a) | Kind::Return(a) => {
                a.iter().map(|x| x.0).collect()
            }
            Kind::Logic(_, id) => vec![*id],
            Kind::Unary(_, a) | Kind::ArmOff(a) => a.clone(),
            Kind::Guard(c, d) => c.iter().map(|x| x.0).chain(d.iter().copied()).collect(),
        }
    }

    fn render(&self, h: &[String]) -> String {
        let arm = |id: u64, code: String| format!("/*<M{id}*/{id} => {code},/*M{id}>*/ ");
        let arms = |a: &[(u64, String)], f: &dyn Fn(&str) -> String| -> String {
            a.iter().map(|(id, new)| arm(*id, f(new))).collect()
        };
        match &self.kind {
            Kind::Arith(op, a) => format!(
                "(match (({}), ({})) {{ (__mut_l, __mut_r) => match {SWITCH} {{ {}_ => __mut_l {op} __mut_r, }} }})",
                h[0],
                h[1],
                arms(a, &|new| format!("__mut_l {new} __mut_r"))
            ),
            Kind::Compare(op, a) => format!(
                "(match (&({}), &({})) {{ (__mut_l, __mut_r) => match {SWITCH} {{ {}_ => *__mut_l {op} *__mut_r, }} }})",
                h[0],
                h[1],
                arms(a, &|new| format!("*__mut_l {new} *__mut_r"))
            ),
            Kind::Logic(is_and, id) => format!(
                "({{ let __mut_and: bool = ({SWITCH} == /*<M{id}*/{id}/*M{id}>*/) != {is_and}; \
                 if ({}) != __mut_and {{ !__mut_and }} else {{ {} }} }})",
                h[0], h[1]
            ),
            Kind::Assign(op, a) => format!(
                "({{ let __mut_r = ({}); match {SWITCH} {{ {}_ => {{ {} {op} __mut_r; }} }} }})",
                h[1],
                arms(a, &|new| format!("{{ {} {new} __mut_r; }}", h[0])),
                h[0]
            ),
            Kind::Unary(op, a) => format!(
                "(match ({}) {{ __mut_v => match {SWITCH} {{ {}_ => {op}__mut_v, }} }})",
                h[0],
                a.iter()
                    .map(|id| arm(*id, "__mut_v".into()))
                    .collect::<String>()
            ),
            Kind::Guard(consts, deletes) => {
                let inner = if consts.is_empty() {
                    format!("({})", h[0])
                } else {
                    format!(
                        "(match {SWITCH} {{ {}_ => ({}), }})",
                        arms(consts, &|c| c.to_string()),
                        h[0]
                    )
                };
                let off: String = deletes
                    .iter()
                    .map(|id| format!("{SWITCH} != /*<M{id}*/{id}/*M{id}>*/ && "))
                    .collect();
                format!("({off}{inner})")
            }
            Kind::Return(a) => format!(
                "match {SWITCH} {{ {}_ => {{}} }} ",
                arms(a, &|x| format!("return ({x})"))
            ),
            Kind::ArmOff(ids) => ids
                .iter()
                .map(|id| format!(" if {SWITCH} != /*<M{id}*/{id}/*M{id}>*/"))
                .collect(),
        }
    }
}

struct Tree {
    edit: usize,
    children: Vec<Tree>,
}

fn render_span(src: &str, range: Range, kids: &[&Tree], edits: &[Edit]) -> String {
    let mut out = String::new();
    let mut pos = range.0;
    for k in kids {
        let e = &edits[k.edit];
        out.push_str(&src[pos..e.range.0]);
        let holes: Vec<String> = e
            .holes
            .iter()
            .map(|&h| {
                let inside: Vec<&Tree> = k
                    .children
                    .iter()
                    .filter(|c| within(edits[c.edit].range, h))
                    .collect();
                render_span(src, h, &inside, edits)
            })
            .collect();
        out.push_str(&format!(
            "/*<E{}*/{}/*E{}>*/",
            k.edit,
            e.render(&holes),
            k.edit
        ));
        pos = e.range.1;
    }
    out.push_str(&src[pos..range.1]);
    out
}

/// The one rewrite of a guard, which its arm's deletion and the guard's constants share.
fn guard_edit(by_node: &mut BTreeMap<(usize, usize, u8), Edit>, g: Range) -> &mut Edit {
    by_node.entry((g.0, g.1, 6)).or_insert(Edit {
        range: g,
        holes: vec![g],
        kind: Kind::Guard(vec![], vec![]),
    })
}

fn within(inner: Range, outer: Range) -> bool {
    outer.0 <= inner.0 && inner.1 <= outer.1
}

fn main() {
    let mut input = String::new();
    std::io::stdin()
        .read_to_string(&mut input)
        .expect("stdin is read");
    let req: Value = serde_json::from_str(&input).expect("the request is JSON");
    let text = req["text"].as_str().expect("text").to_string();
    let src = Source::new(&text);
    let mut not_switchable: BTreeMap<String, String> = BTreeMap::new();
    let file = match syn::parse_file(&text) {
        Ok(f) => f,
        Err(e) => {
            for m in req["mutants"].as_array().unwrap() {
                not_switchable.insert(m["id"].to_string(), format!("the file does not parse: {e}"));
            }
            println!(
                "{}",
                json!({"text": text, "edits": {}, "not_switchable": not_switchable})
            );
            return;
        }
    };
    let mut sites = Sites {
        src: &src,
        at: BTreeMap::new(),
        guard_of: BTreeMap::new(),
    };
    sites.visit_file(&file);

    // Mutants → edits, one edit per rewritten node.
    let mut by_node: BTreeMap<(usize, usize, u8), Edit> = BTreeMap::new();
    for m in req["mutants"].as_array().unwrap() {
        let id = m["id"].as_u64().unwrap();
        let start = &m["span"]["start"];
        let at = (
            start["line"].as_u64().unwrap() as usize,
            start["column"].as_u64().unwrap() as usize,
        );
        let repl = m["replacement"].as_str().unwrap_or("").to_string();
        let mut refuse = |why: &str| {
            not_switchable.insert(id.to_string(), why.to_string());
        };
        match m["genre"].as_str().unwrap_or("") {
            "FnValue" => {
                let pos = src.offset(LineColumn {
                    line: at.0,
                    column: at.1 - 1,
                });
                let e = by_node.entry((pos, pos, 0)).or_insert(Edit {
                    range: (pos, pos),
                    holes: vec![],
                    kind: Kind::Return(vec![]),
                });
                if let Kind::Return(a) = &mut e.kind {
                    a.push((id, repl));
                }
            }
            "BinaryOperator" | "UnaryOperator" => match sites.at.get(&at) {
                Some(Site::Binary {
                    node,
                    lhs,
                    rhs,
                    op,
                    has_let,
                }) => {
                    let (tag, kind) = match op.as_str() {
                        "&&" | "||" if *has_let => {
                            refuse("an operand of a `let` chain");
                            continue;
                        }
                        "&&" | "||" => (1, Kind::Logic(op == "&&", id)),
                        "==" | "!=" | "<" | ">" | "<=" | ">=" => {
                            (2, Kind::Compare(op.clone(), vec![]))
                        }
                        o if o.ends_with('=') => (3, Kind::Assign(op.clone(), vec![])),
                        _ => (4, Kind::Arith(op.clone(), vec![])),
                    };
                    let e = by_node.entry((node.0, node.1, tag)).or_insert(Edit {
                        range: *node,
                        holes: vec![*lhs, *rhs],
                        kind,
                    });
                    match &mut e.kind {
                        Kind::Arith(_, a) | Kind::Compare(_, a) | Kind::Assign(_, a) => {
                            a.push((id, repl))
                        }
                        Kind::Logic(_, first) if *first != id => {
                            refuse("a second mutant of one `&&`/`||`")
                        }
                        _ => {}
                    }
                }
                Some(Site::Unary { node, operand, op }) => {
                    let e = by_node.entry((node.0, node.1, 5)).or_insert(Edit {
                        range: *node,
                        holes: vec![*operand],
                        kind: Kind::Unary(op.clone(), vec![]),
                    });
                    if let Kind::Unary(_, a) = &mut e.kind {
                        a.push(id);
                    }
                }
                _ => refuse("no operator at the mutant's span"),
            },
            "MatchArm" => match sites.at.get(&at) {
                Some(Site::Arm { guard: Some(g), .. }) => {
                    if let Kind::Guard(_, d) = &mut guard_edit(&mut by_node, *g).kind {
                        d.push(id);
                    }
                }
                Some(Site::Arm {
                    pat_end,
                    guard: None,
                }) => {
                    let e = by_node.entry((*pat_end, *pat_end, 7)).or_insert(Edit {
                        range: (*pat_end, *pat_end),
                        holes: vec![],
                        kind: Kind::ArmOff(vec![]),
                    });
                    if let Kind::ArmOff(d) = &mut e.kind {
                        d.push(id);
                    }
                }
                _ => refuse("no match arm at the mutant's span"),
            },
            "MatchArmGuard" => {
                let arm = sites.guard_of.get(&at).and_then(|p| sites.at.get(p));
                match arm {
                    Some(Site::Arm { guard: Some(g), .. }) => {
                        if let Kind::Guard(c, _) = &mut guard_edit(&mut by_node, *g).kind {
                            c.push((id, repl));
                        }
                    }
                    _ => refuse("no guard at the mutant's span"),
                }
            }
            g => refuse(&format!("genre {g} is not handled")),
        }
    }

    // The edits nest (an operand holds other rewrites); build that tree. Zero-width
    // insertions go before a node that starts at the same place.
    let mut edits: Vec<Edit> = by_node.into_values().collect();
    // A guard's rewrite holds a rewrite of its whole expression (same range): guards first.
    let is_guard = |e: &Edit| matches!(e.kind, Kind::Guard(..));
    edits.sort_by_key(|e| {
        (
            e.range.0,
            e.range.1 != e.range.0,
            std::cmp::Reverse(e.range.1),
            !is_guard(e),
        )
    });
    let mut roots: Vec<Tree> = Vec::new();
    let mut dropped = vec![false; edits.len()];
    for i in 0..edits.len() {
        // Descend to the innermost edit that holds this one: the path of child indices.
        let r = edits[i].range;
        let mut path = Vec::new();
        let ok = {
            let mut level = &roots;
            loop {
                let Some(last) = level.last() else {
                    break true;
                };
                let p = &edits[last.edit];
                let inside = within(r, p.range) && (p.range != r || is_guard(p));
                if !inside {
                    // Disjoint from the last sibling, or overlapping it (refused).
                    break r.0 >= p.range.1;
                }
                if !p.holes.iter().any(|&h| within(r, h)) {
                    break false;
                }
                path.push(level.len() - 1);
                level = &last.children;
            }
        };
        let mut level = &mut roots;
        for k in path {
            level = &mut level[k].children;
        }
        if ok {
            level.push(Tree {
                edit: i,
                children: vec![],
            });
        } else {
            dropped[i] = true;
            for id in edits[i].ids() {
                not_switchable.insert(id.to_string(), "overlaps another rewrite".into());
            }
        }
    }
    let out = render_span(
        &text,
        (0, text.len()),
        &roots.iter().collect::<Vec<_>>(),
        &edits,
    );
    let map: BTreeMap<String, Vec<u64>> = edits
        .iter()
        .enumerate()
        .filter(|(i, _)| !dropped[*i])
        .map(|(i, e)| (format!("E{i}"), e.ids()))
        .collect();
    println!(
        "{}",
        json!({"text": out, "edits": map, "not_switchable": not_switchable})
    );
}
