/*
 * slam-ann native CPU kernels: the RBPF's hot loops fused by hand, one particle per OpenMP task.
 *
 * They compute what the tensor programs in slam_ann/rbpf/{likelihood,scanmatch}.py and
 * slam_ann/grid/occupancy.py compute (those stay the reference and the GPU path):
 *   - score_poses: per pose, the sum over beams of GMapping's per-endpoint score (or
 *                  log-likelihood) against the cell's target point;
 *   - climb:       GMapping's hill climb (ScanMatcher::optimize) for every particle;
 *   - integrate:   one scan into every particle's map: visits, hits, mean hit points and the
 *                  match field, counted per beam (GMapping) or once per cell and scan.
 * Map layout: slam_ann/grid/pool.py: every particle's map is a row of a tile table (P, TT) whose
 * entries name rows of one shared pool of 32x32-cell tiles (-1: never written, reads as empty);
 * a map writes only tiles it owns alone (refcount 1) and copies a shared tile first (copy on
 * write). Word bits: slam_ann/grid/cells.py (visits:8 | hits:4 | - | target:1 | tx:8 | ty:8).
 * match_target: gmapping_mean adds a parallel pool plane acc of (sum x, sum y, n) int32 per cell
 * (GMapping's PointAccumulator in fixed point), copied with its tile; NULL in the other modes.
 * Endpoints are computed in float32 in the same operation order as the torch code, without FMA contraction (-ffp-contract=off), so cells and
 * integer map contents agree bit for bit; score sums differ only in summation order.
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define PI_D 3.14159265358979323846
/* The word and pool layout comes from Python (slam_ann/rbpf/native/__init__.py passes
 * slam_ann.grid.cells / slam_ann.grid.pool constants as -D flags); layout() reports it back and a
 * test compares, so the numbers live in one place. KEY_SHIFT orders match-field candidates
 * (slam_ann.grid.occupancy.target_key). */
#if !defined(TILE_SHIFT) || !defined(VISITS_SHIFT) || !defined(HITS_SHIFT) ||                 \
    !defined(TARGET_SHIFT) || !defined(TX_SHIFT) || !defined(MAX_VISITS) || !defined(MAX_HITS) || \
    !defined(SUBCELL_SHIFT) || !defined(Q_MIN) || !defined(Q_MAX) || !defined(H_FREE) ||        \
    !defined(H_FRESH) || !defined(H_CAP) || !defined(H_ERROR) || !defined(KEY_SHIFT) ||        \
    !defined(ACC_SHIFT) || !defined(ACC_MAX) || !defined(TARGET_CENTRES) ||                    \
    !defined(TARGET_MEAN_HITS) || !defined(TARGET_GMAPPING_MEAN)
#error "build through slam_ann.rbpf.native.load(): the layout comes as -D flags"
#endif
#define TILE_MASK ((1 << TILE_SHIFT) - 1)
#define TARGET_BIT (1 << TARGET_SHIFT)
#define SUBCELL (1 << SUBCELL_SHIFT)
#define CELL_BITS (2 * TILE_SHIFT) /* logical cell index -> (tile position, word in tile) */
#define CELL_MASK ((1 << CELL_BITS) - 1)
#define TILE_WORDS (1 << CELL_BITS)
#define ACC_FIELDS 3 /* sum x, sum y, n (slam_ann.grid.cells.ACC_FIELDS) */
#define ACC_HALF (1 << (ACC_SHIFT - 1))

/* The layout this library was built with, in slam_ann.rbpf.native.layout_values() order. */
void layout(int64_t *out) {
    const int64_t v[] = {TILE_SHIFT, VISITS_SHIFT, HITS_SHIFT, TARGET_SHIFT, TX_SHIFT,
                         MAX_VISITS, MAX_HITS,     SUBCELL_SHIFT, Q_MIN,      Q_MAX,
                         H_FREE,     H_FRESH,      H_CAP,      H_ERROR,     KEY_SHIFT,
                         ACC_SHIFT,  ACC_MAX,      TARGET_CENTRES, TARGET_MEAN_HITS,
                         TARGET_GMAPPING_MEAN};
    for (size_t i = 0; i < sizeof v / sizeof v[0]; i++) out[i] = v[i];
}

/* mark bits (per cell, per thread, during one particle's update) */
#define M_VISITED 1
#define M_HIT 2
#define M_BEFORE 4
#define M_RECOMPUTED 8

typedef struct {
    int64_t width, height, tiles_x, tiles_per_map;
} Geometry;

/* One map's view: the pool (its accumulators or NULL) and this map's row of the tile table. */
typedef struct {
    const int32_t *tiles;
    const int32_t *acc;
    const int32_t *tab;
} MapView;

static inline int32_t read_cell(const MapView *m, int64_t c) {
    int32_t t = m->tab[c >> CELL_BITS];
    return t < 0 ? 0 : m->tiles[((int64_t)t << CELL_BITS) | (c & CELL_MASK)];
}

/* Two selects rather than nested ones (the same value whenever lo <= hi, as at every call), so
 * loops over clampf vectorise. */
static inline float clampf(float x, float lo, float hi) {
    float a = x < lo ? lo : x;
    return a > hi ? hi : a;
}

/* floorf for |x| < 2^31 without a libm call: x86-64's baseline (SSE2) has no rounding
 * instruction, so a portable build called floorf for every endpoint of every candidate pose
 * (measured: the hill climb 30 % slower than with -march=native). Bit-identical to floorf here;
 * floor_clamped clamps first, so any finite input is in range. */
static inline float floor_small(float x) {
#ifdef __SSE4_1__
    /* with a rounding instruction (the x86-64-v3 build), floorf is one instruction and, unlike
     * the conversion below, vectorises; equal values (floorf keeps the sign of -0, which no
     * result reads: a zero offset or cell index is the same either way) */
    return floorf(x);
#else
    float t = (float)(int32_t)x;
    return t - (float)(t > x);
#endif
}

static inline float floor_clamped(float x, float lo, float hi) {
    return clampf(floor_small(clampf(x, lo - 1.0f, hi + 1.0f)), lo, hi);
}

static inline int64_t flat(const Geometry *g, int64_t ix, int64_t iy) {
    int64_t tile = (iy >> TILE_SHIFT) * g->tiles_x + (ix >> TILE_SHIFT);
    return (tile << (2 * TILE_SHIFT)) | ((iy & TILE_MASK) << TILE_SHIFT) | (ix & TILE_MASK);
}

static inline int32_t w_visits(int32_t w) { return (w >> VISITS_SHIFT) & 0xFF; }
static inline int32_t w_hits(int32_t w) { return (w >> HITS_SHIFT) & MAX_HITS; }
static inline int w_has(int32_t w) { return (w & TARGET_BIT) != 0; }
static inline int32_t w_tx(int32_t w) { return (int8_t)((w >> TX_SHIFT) & 0xFF); }
static inline int32_t w_ty(int32_t w) { return (int8_t)(w & 0xFF); }

static inline int32_t make_word(int32_t v, int32_t h, int has, int32_t tx, int32_t ty) {
    uint32_t u = ((uint32_t)v << VISITS_SHIFT) | ((uint32_t)h << HITS_SHIFT) |
                 (has ? (uint32_t)TARGET_BIT : 0u) | (((uint32_t)tx & 0xFFu) << TX_SHIFT) |
                 ((uint32_t)ty & 0xFFu);
    return (int32_t)u;
}

/* The cell (offset per axis) a target offset t in 1/SUBCELL units lies in (cells.target_cell). */
static inline int32_t target_cell(int32_t t) { return (t + SUBCELL / 2) >> SUBCELL_SHIFT; }

/* Floor division by b > 0. */
static inline int64_t floor_div(int64_t a, int64_t b) {
    int64_t q = a / b;
    return (a % b != 0 && a < 0) ? q - 1 : q;
}

/* A hit's sub-cell position frac (cell units from the low corner) in 1/2^ACC_SHIFT cell from the
 * centre, rounded half up (cells.acc_units). */
static inline int32_t acc_units(float frac) {
    float x = clampf((frac - 0.5f) * (float)(1 << ACC_SHIFT) + 0.5f, -(float)ACC_HALF,
                     (float)(ACC_HALF - 1));
    return (int32_t)floor_small(x);
}

/* The word target (1/SUBCELL units, [Q_MIN, Q_MAX]) of the accumulated mean s / n
 * (cells.acc_target). */
static inline int32_t acc_target(int32_t s, int32_t n) {
    const int64_t step = 1 << (ACC_SHIFT - SUBCELL_SHIFT);
    int64_t d = n > 0 ? n : 1;
    int64_t q = floor_div((int64_t)s + d * (step / 2), d * step);
    return (int32_t)(q < Q_MIN ? Q_MIN : (q > Q_MAX ? Q_MAX : q));
}

/* The mean s / n as a float offset from the centre in cells (cells.acc_offset). */
static inline float acc_offset(int32_t s, int32_t n) {
    return ((float)s / (float)(n > 0 ? n : 1)) * (1.0f / (float)(1 << ACC_SHIFT));
}

/* Add (sx, sy, n) to an accumulator; past ACC_MAX hits sums and count halve together
 * (occupancy.accumulate). */
static inline void accumulate(int32_t *a, int32_t sx, int32_t sy, int32_t n) {
    int64_t x = (int64_t)a[0] + sx, y = (int64_t)a[1] + sy, c = (int64_t)a[2] + n;
    while (c > ACC_MAX) {
        c = (c + 1) >> 1;
        x >>= 1;
        y >>= 1;
    }
    a[0] = (int32_t)x;
    a[1] = (int32_t)y;
    a[2] = (int32_t)c;
}

static inline int is_occupied(int32_t w, float fullness) {
    int32_t v = w_visits(w), h = w_hits(w);
    return v > 0 && (float)h > fullness * (float)v;
}

/* The squared distance (cells^2) from endpoint (u, v) to what a cell's target names: with
 * `mean_hits`, the target point itself (GMapping's mean hit point); otherwise the centre of the
 * occupied cell the target lies in (the distance between cell centres, which keeps a straight
 * wall's score the same along it). */
static inline float target_d2(float u, float v, float cx, float cy, int32_t w, int mean_hits) {
    if (mean_hits) {
        float dx = u - (cx + 0.5f + (float)w_tx(w) / (float)SUBCELL);
        float dy = v - (cy + 0.5f + (float)w_ty(w) / (float)SUBCELL);
        return dx * dx + dy * dy;
    }
    int32_t ox = target_cell(w_tx(w)), oy = target_cell(w_ty(w));
    return (float)(ox * ox + oy * oy);
}

/* Per-endpoint value, GMapping's exp(-|mu|^2 / sigma) (score) or -|mu|^2 / lsigma
 * (log-likelihood), read at the four cell centres around the endpoint and interpolated bilinearly
 * (a cell without a target contributes `none`): continuous in the endpoint. */
#define LUT_SIZE 32 /* squared cell offsets of a window up to k = 3: at most 18 */

/* mode: TARGET_CENTRES (the occupied cell's centre), TARGET_MEAN_HITS (the point in the word) or
 * TARGET_GMAPPING_MEAN (the point in the accumulators of the cell the word names); the values
 * come from slam_ann.rbpf.native with the layout. */
typedef struct {
    float scale, none;
    int is_score, mode;
    float lut[LUT_SIZE]; /* centres mode: value by integer squared offset */
} Scoring;

static Scoring make_scoring(float scale, int is_score, float none, int mode) {
    Scoring sc = {scale, none, is_score, mode, {0}};
    for (int i = 0; i < LUT_SIZE; i++) sc.lut[i] = is_score ? expf(scale * (float)i) : scale * (float)i;
    return sc;
}

/* gmapping_mean: the squared distance from (u, v) to the accumulated mean hit point of the
 * occupied cell the word w of cell (cx, cy) names (likelihood.accumulated_d2, same operation
 * order). */
static inline float accumulated_d2(const MapView *m, const Geometry *g, float u, float v,
                                   float cx, float cy, int32_t w) {
    int32_t ox = target_cell(w_tx(w)), oy = target_cell(w_ty(w));
    float fx = cx + (float)ox, fy = cy + (float)oy;
    int64_t c = flat(g, (int64_t)fx, (int64_t)fy);
    int32_t t = m->tab[c >> CELL_BITS];
    int32_t sx = 0, sy = 0, n = 0;
    if (t >= 0) {
        const int32_t *a = m->acc + ((((int64_t)t << CELL_BITS) | (c & CELL_MASK)) * ACC_FIELDS);
        sx = a[0];
        sy = a[1];
        n = a[2];
    }
    float dx = u - ((fx + 0.5f) + acc_offset(sx, n));
    float dy = v - ((fy + 0.5f) + acc_offset(sy, n));
    return dx * dx + dy * dy;
}

static inline float corner_value(const MapView *m, const Geometry *g, int32_t w, float u,
                                 float v, float cx, float cy, const Scoring *sc) {
    if (!w_has(w)) return sc->none;
    if (sc->mode == TARGET_CENTRES) {
        int32_t ox = target_cell(w_tx(w)), oy = target_cell(w_ty(w));
        return sc->lut[ox * ox + oy * oy];
    }
    float d2 = sc->mode == TARGET_GMAPPING_MEAN ? accumulated_d2(m, g, u, v, cx, cy, w)
                             : target_d2(u, v, cx, cy, w, 1);
    return sc->is_score ? expf(sc->scale * d2) : sc->scale * d2;
}

/* corner_value in centres mode, from the word alone: a select instead of a branch, so the
 * block loop in centre_values vectorises (a word without target reads `none`; its target bits
 * are read anyway, masked into the table). lut and none come as plain values: the compiler does
 * not gather through a struct member. */
static inline float centre_value(int32_t w, const float *lut, float none) {
    int32_t ox = target_cell(w_tx(w)), oy = target_cell(w_ty(w));
    float lv = lut[(ox * ox + oy * oy) & (LUT_SIZE - 1)]; /* < 19 with a target */
    return w_has(w) ? lv : none;
}

/* Read by a never-written tile: one shared page of empty cells, so a read needs no branch on
 * the cell itself. */
static const int32_t ZERO_TILE[TILE_WORDS];

static inline const int32_t *tile_words(const MapView *m, int64_t tile) {
    int32_t t = m->tab[tile];
    return t < 0 ? ZERO_TILE : m->tiles + ((int64_t)t << CELL_BITS);
}

static inline float endpoint_value(const MapView *map, const Geometry *g, float u, float v,
                                   const Scoring *sc) {
    float uu = u - 0.5f, vv = v - 0.5f;
    float x0 = floor_clamped(uu, 0.0f, (float)(g->width - 2));
    float y0 = floor_clamped(vv, 0.0f, (float)(g->height - 2));
    float fx = clampf(uu - x0, 0.0f, 1.0f), fy = clampf(vv - y0, 0.0f, 1.0f);
    int64_t ix = (int64_t)x0, iy = (int64_t)y0;
    int32_t w00, w10, w01, w11;
    if ((ix & TILE_MASK) != TILE_MASK && (iy & TILE_MASK) != TILE_MASK) {
        /* the 2x2 block lies in one tile (31 of 32 rows and columns): one table look-up */
        const int32_t *tw = tile_words(map, flat(g, ix, iy) >> CELL_BITS);
        int64_t in = ((iy & TILE_MASK) << TILE_SHIFT) | (ix & TILE_MASK);
        w00 = tw[in];
        w10 = tw[in + 1];
        w01 = tw[in + (1 << TILE_SHIFT)];
        w11 = tw[in + (1 << TILE_SHIFT) + 1];
    } else {
        w00 = read_cell(map, flat(g, ix, iy));
        w10 = read_cell(map, flat(g, ix + 1, iy));
        w01 = read_cell(map, flat(g, ix, iy + 1));
        w11 = read_cell(map, flat(g, ix + 1, iy + 1));
    }
    float v00 = corner_value(map, g, w00, u, v, x0, y0, sc);
    float v10 = corner_value(map, g, w10, u, v, x0 + 1.0f, y0, sc);
    float v01 = corner_value(map, g, w01, u, v, x0, y0 + 1.0f, sc);
    float v11 = corner_value(map, g, w11, u, v, x0 + 1.0f, y0 + 1.0f, sc);
    float bottom = v00 + fx * (v10 - v00);
    float top = v01 + fx * (v11 - v01);
    return bottom + fy * (top - bottom);
}

static float score_one(const MapView *map, const Geometry *g, const float rot[4],
                       const float shift[2], const float *pts, int64_t B, const Scoring *sc) {
    double acc = 0.0;
    for (int64_t b = 0; b < B; b++) {
        float px = pts[2 * b], py = pts[2 * b + 1];
        float u = px * rot[0] + py * rot[2] + shift[0];
        float v = px * rot[1] + py * rot[3] + shift[1];
        acc += endpoint_value(map, g, u, v, sc);
    }
    return (float)acc;
}

/* Centres mode, endpoints in blocks of BLOCK: the values of n <= BLOCK endpoints, in val. The
 * same float operations as endpoint_value, per endpoint and in the same order (fp-contract is off,
 * so a vectorised lane rounds as the scalar code), but split into passes: pass 1 (cell and
 * fractions) and pass 3 (look-up and bilinear mix) are loops over the block the compiler
 * vectorises, and only pass 2 (reading the four words) stays scalar. Measured on MIT CSAIL: the
 * hill climb's per-endpoint work was the whole process's largest cost (43 % of its CPU). */
#define BLOCK 32

static void centre_values(const MapView *map, const Geometry *g, const float *ruv,
                          const float shift[2], int n, const Scoring *sc, float *val) {
    float fxv[BLOCK], fyv[BLOCK];
    int32_t ixv[BLOCK], iyv[BLOCK];
    int32_t w00[BLOCK], w10[BLOCK], w01[BLOCK], w11[BLOCK];
    const float xmax = (float)(g->width - 2), ymax = (float)(g->height - 2);
    for (int i = 0; i < n; i++) {
        float uu = (ruv[2 * i] + shift[0]) - 0.5f, vv = (ruv[2 * i + 1] + shift[1]) - 0.5f;
        float x0 = floor_clamped(uu, 0.0f, xmax), y0 = floor_clamped(vv, 0.0f, ymax);
        fxv[i] = clampf(uu - x0, 0.0f, 1.0f);
        fyv[i] = clampf(vv - y0, 0.0f, 1.0f);
        ixv[i] = (int32_t)x0;
        iyv[i] = (int32_t)y0;
    }
    for (int i = 0; i < n; i++) {
        int64_t ix = ixv[i], iy = iyv[i];
        if ((ix & TILE_MASK) != TILE_MASK && (iy & TILE_MASK) != TILE_MASK) {
            const int32_t *tw = tile_words(map, flat(g, ix, iy) >> CELL_BITS);
            int64_t in = ((iy & TILE_MASK) << TILE_SHIFT) | (ix & TILE_MASK);
            w00[i] = tw[in];
            w10[i] = tw[in + 1];
            w01[i] = tw[in + (1 << TILE_SHIFT)];
            w11[i] = tw[in + (1 << TILE_SHIFT) + 1];
        } else {
            w00[i] = read_cell(map, flat(g, ix, iy));
            w10[i] = read_cell(map, flat(g, ix + 1, iy));
            w01[i] = read_cell(map, flat(g, ix, iy + 1));
            w11[i] = read_cell(map, flat(g, ix + 1, iy + 1));
        }
    }
    const float *lut = sc->lut, none = sc->none;
    for (int i = 0; i < n; i++) {
        float v00 = centre_value(w00[i], lut, none), v10 = centre_value(w10[i], lut, none);
        float v01 = centre_value(w01[i], lut, none), v11 = centre_value(w11[i], lut, none);
        float bottom = v00 + fxv[i] * (v10 - v00);
        float top = v01 + fxv[i] * (v11 - v01);
        val[i] = bottom + fyv[i] * (top - bottom);
    }
}

/* score_one for a hill-climb candidate that only counts if it beats `bar`: every endpoint's
 * score lies in [0, 1] (exp(-d^2/sigma) and its bilinear mixes; a cell without target scores 0),
 * so once the sum so far plus one per endpoint left cannot exceed `bar`, the final sum cannot
 * either and the candidate is given up (-inf). The climb only takes a candidate whose score is
 * strictly above both the other candidates' and the current pose's, so giving up such a
 * candidate never changes the pose it picks: results equal scoring every candidate in full
 * (the tensor programs), with 10-20 % fewer endpoints read on MIT CSAIL. Checked every 32
 * endpoints (BLOCK). */
static float score_above(const MapView *map, const Geometry *g, const float *ruv,
                         const float shift[2], int64_t B, const Scoring *sc, float bar) {
    double acc = 0.0;
    if (sc->mode == TARGET_CENTRES) {
        float val[BLOCK];
        for (int64_t b0 = 0; b0 < B; b0 += BLOCK) {
            int n = B - b0 < BLOCK ? (int)(B - b0) : BLOCK;
            centre_values(map, g, ruv + 2 * b0, shift, n, sc, val);
            /* summed one endpoint after another, in double: the order of the scalar loop */
            for (int i = 0; i < n; i++) acc += val[i];
            if (n == BLOCK && acc + (double)(B - b0 - BLOCK) < (double)bar) return -INFINITY;
        }
        return (float)acc;
    }
    for (int64_t b = 0; b < B; b++) {
        /* ruv holds (px r00 + py r10, px r01 + py r11): adding the shift last is the operation
         * order of score_one, so the endpoint is the same float */
        float u = ruv[2 * b] + shift[0];
        float v = ruv[2 * b + 1] + shift[1];
        acc += endpoint_value(map, g, u, v, sc);
        if ((b & 31) == 31 && acc + (double)(B - 1 - b) < (double)bar) return -INFINITY;
    }
    return (float)acc;
}

/* The rotated points of one orientation, ruv (B, 2); the four translation moves of a round share
 * the current pose's rotation, so they are rotated once per round. */
static void rotate_points(const float rot[4], const float *pts, int64_t B, float *ruv) {
    for (int64_t b = 0; b < B; b++) {
        float px = pts[2 * b], py = pts[2 * b + 1];
        ruv[2 * b] = px * rot[0] + py * rot[2];
        ruv[2 * b + 1] = px * rot[1] + py * rot[3];
    }
}

/* Allocation failures. Every entry point returns the size in bytes of an allocation that failed
 * during the call (0: none), so Python raises one error naming it; without the check a NULL
 * scratch would be written through and the process would end on a signal. */
static inline void note_failure(int64_t *failed, size_t bytes) {
#pragma omp atomic write
    *failed = (int64_t)bytes;
}

static _Thread_local float *tl_ruv = NULL;
static _Thread_local int64_t tl_ruv_cap = 0;

/* Per-thread (2 * B) floats for two rotations (current, turned), reused across calls. */
static float *ruv_scratch(int64_t B) {
    if (4 * B > tl_ruv_cap) {
        free(tl_ruv);
        tl_ruv = (float *)malloc(sizeof(float) * (size_t)(4 * B));
        tl_ruv_cap = tl_ruv ? 4 * B : 0;
    }
    return tl_ruv;
}

/* unseen_endpoints. An endpoint is seen when each of the four cells its bilinear read mixes holds
 * something: a visit (a beam crossed or ended in it) or a target (an occupied cell within the
 * match window). An endpoint in never-touched space tells nothing about the pose, yet GMapping's
 * score counts it as a miss: walls ahead of a robot exploring a corridor are not mapped yet, so
 * poses lagging behind score higher and the corridor comes out short. With any one of the four
 * the read's ramp at the edge of the map pushes the other way; with visits alone the cells just
 * behind a wall's surface (never crossed, but within the window of its hits) drop half the
 * wall's beams (docs/accuracy.md). The tensor twin is likelihood.seen_endpoints. */
static inline int endpoint_seen(const MapView *map, const Geometry *g, float u, float v) {
    float uu = u - 0.5f, vv = v - 0.5f;
    int64_t ix = (int64_t)floor_clamped(uu, 0.0f, (float)(g->width - 2));
    int64_t iy = (int64_t)floor_clamped(vv, 0.0f, (float)(g->height - 2));
    return read_cell(map, flat(g, ix, iy)) && read_cell(map, flat(g, ix + 1, iy)) &&
           read_cell(map, flat(g, ix, iy + 1)) && read_cell(map, flat(g, ix + 1, iy + 1));
}

static _Thread_local float *tl_seen = NULL;
static _Thread_local int64_t tl_seen_cap = 0;

/* The points of pts (B, 2) whose endpoints at (rot, shift) are seen, in order, in per-thread
 * scratch; returns their count (-1 when the scratch cannot be had). Scoring the kept points
 * sums the same values in the same order as scoring all with the unseen ones as 0. */
static int64_t seen_points(const MapView *map, const Geometry *g, const float rot[4],
                           const float shift[2], const float *pts, int64_t B, const float **out) {
    if (2 * B > tl_seen_cap) {
        free(tl_seen);
        tl_seen = (float *)malloc(sizeof(float) * (size_t)(2 * B));
        tl_seen_cap = tl_seen ? 2 * B : 0;
        if (!tl_seen) return -1;
    }
    int64_t n = 0;
    for (int64_t b = 0; b < B; b++) {
        float px = pts[2 * b], py = pts[2 * b + 1];
        float u = px * rot[0] + py * rot[2] + shift[0];
        float v = px * rot[1] + py * rot[3] + shift[1];
        if (endpoint_seen(map, g, u, v)) {
            tl_seen[2 * n] = px;
            tl_seen[2 * n + 1] = py;
            n++;
        }
    }
    *out = tl_seen;
    return n;
}

/* rot (R, 4) = [r00, r01, r10, r11] and shift (R, 2), as slam_ann.grid.frame.grid_transform. */
int64_t score_poses(const int32_t *tiles, const int32_t *acc, const int32_t *table,
                 int64_t tiles_per_map, int64_t width, int64_t height, int64_t tiles_x,
                 const int64_t *map_ids, const float *rot, const float *shift, int64_t R,
                 const float *pts, int64_t B, float scale, int is_score, float none, int mode,
                 int skip_unseen, float *out, int nthreads) {
    Geometry g = {width, height, tiles_x, tiles_per_map};
    Scoring sc = make_scoring(scale, is_score, none, mode);
    int64_t failed = 0;
#pragma omp parallel for schedule(dynamic, 4) num_threads(nthreads)
    for (int64_t r = 0; r < R; r++) {
        MapView m = {tiles, acc, table + map_ids[r] * tiles_per_map};
        const float *use = pts;
        int64_t n = B;
        if (skip_unseen) n = seen_points(&m, &g, rot + 4 * r, shift + 2 * r, pts, B, &use);
        if (n < 0) note_failure(&failed, sizeof(float) * (size_t)(2 * B));
        out[r] = n < 0 ? NAN : score_one(&m, &g, rot + 4 * r, shift + 2 * r, use, n, &sc);
    }
    return failed;
}

static void pose_frame(const double pose[3], const double origin[2], double res, float rot[4],
                       float shift[2]) {
    float c = (float)(cos(pose[2]) / res), s = (float)(sin(pose[2]) / res);
    rot[0] = c;
    rot[1] = s;
    rot[2] = -s;
    rot[3] = c;
    shift[0] = (float)((pose[0] - origin[0]) / res);
    shift[1] = (float)((pose[1] - origin[1]) / res);
}

/* motion_prior: the climb maximises score - prior * d^2 / 2, d the Mahalanobis distance of a pose
 * from the particle's motion sample under the motion model's std (sxy, sth). A direction the
 * scan cannot fix (along a corridor with nothing in it) then stays where the motion model put the
 * particle, where GMapping's climb follows the tiny score differences the map's incompleteness
 * leaves (docs/accuracy.md). The same operations as likelihood.prior_penalty. */
static inline float prior_penalty(const double c[3], const double s[3], double prior, double sxy,
                                  double sth) {
    if (prior == 0.0) return 0.0f;
    double dx = c[0] - s[0], dy = c[1] - s[1], dt = c[2] - s[2];
    return (float)(prior * 0.5 * (dx * dx / (sxy * sxy) + dy * dy / (sxy * sxy) + dt * dt / (sth * sth)));
}

/* GMapping's moves: Front, Back, Left, Right, TurnLeft, TurnRight (map frame). */
static const double MOVES[6][3] = {{1, 0, 0}, {-1, 0, 0}, {0, -1, 0},
                                   {0, 1, 0}, {0, 0, 1},  {0, 0, -1}};

int64_t climb(const int32_t *tiles, const int32_t *acc, const int32_t *table,
           int64_t tiles_per_map, int64_t width, int64_t height, int64_t tiles_x, int64_t P,
           double *poses, const double *origin, double res, const float *pts, int64_t B,
           float scale, int mode, double lstep, double astep, int iterations, int max_rounds,
           int skip_unseen, double prior, double prior_sxy, double prior_sth, int search_half,
           double search_step, float *out_score, int32_t *out_rounds, int nthreads) {
    Geometry g = {width, height, tiles_x, tiles_per_map};
    Scoring sc = make_scoring(scale, 1, 0.0f, mode);
    int64_t failed = 0;
#pragma omp parallel for schedule(dynamic, 1) num_threads(nthreads)
    for (int64_t p = 0; p < P; p++) {
        MapView mv = {tiles, acc, table + p * tiles_per_map};
        const MapView *map = &mv;
        double cur[3] = {poses[3 * p], poses[3 * p + 1], poses[3 * p + 2]};
        float rot[4], shift[2];
        pose_frame(cur, origin, res, rot, shift);
        /* The particle's beams for the whole climb: all, or those seen from its start pose. */
        const float *bp = pts;
        int64_t nb = B;
        if (skip_unseen) nb = seen_points(map, &g, rot, shift, pts, B, &bp);
        float *ruv = nb < 0 ? NULL : ruv_scratch(nb > 0 ? nb : 1);
        if (!ruv) { /* no scratch: the particle keeps its pose, with a NaN score */
            note_failure(&failed, sizeof(float) * (size_t)(nb < 0 ? 2 * B : 4 * (nb > 0 ? nb : 1)));
            out_score[p] = NAN;
            out_rounds[p] = 0;
            continue;
        }
        /* cur_score is the objective: the score less the prior's penalty, 0 at the start */
        const double start[3] = {cur[0], cur[1], cur[2]};
        float cur_score = score_one(map, &g, rot, shift, bp, nb, &sc);
        /* heading_search: headings start + j * step, j = -half..half, scored before the climb,
         * which starts from the best if it beats the motion sample (kernels.Kernels.scan_match:
         * the same candidates in the same order, first maximum wins). */
        if (search_half > 0) {
            double cand[3] = {start[0], start[1], start[2]};
            double pick = start[2];
            for (int j = -search_half; j <= search_half; j++) {
                if (j == 0) continue;
                cand[2] = start[2] + (double)j * search_step;
                pose_frame(cand, origin, res, rot, shift);
                rotate_points(rot, bp, nb, ruv);
                float pen = prior_penalty(cand, start, prior, prior_sxy, prior_sth);
                float s = score_above(map, &g, ruv, shift, nb, &sc, cur_score + pen) - pen;
                if (s > cur_score) {
                    cur_score = s;
                    pick = cand[2];
                }
            }
            cur[2] = pick;
        }
        float best = -1.0f;
        double steps[3] = {lstep, lstep, astep};
        int refinements = 0, rounds = 0, keep = 1, back = -1, moved = -1;
        while (keep && rounds < max_rounds) {
            rounds++;
            if (best >= cur_score) {
                refinements++;
                steps[0] *= 0.5;
                steps[1] *= 0.5;
                steps[2] *= 0.5;
                back = -1; /* new steps: the opposite move is a new pose */
            }
            best = cur_score;
            double pick[3] = {cur[0], cur[1], cur[2]};
            float top = -INFINITY;
            pose_frame(cur, origin, res, rot, shift);
            rotate_points(rot, bp, nb, ruv);
            for (int m = 0; m < 6; m++) {
                /* Right after a move by MOVES[last] at unchanged steps, the opposite move goes
                 * back to the previous pose, which scored below the current one: it can be the
                 * top only if no candidate beats the current pose, when nothing is taken. */
                if (m == back) continue;
                double cand[3];
                for (int d = 0; d < 3; d++) cand[d] = cur[d] + MOVES[m][d] * steps[d];
                pose_frame(cand, origin, res, rot, shift);
                const float *cand_ruv = ruv; /* translations: the current rotation */
                if (MOVES[m][2] != 0.0) {
                    rotate_points(rot, bp, nb, ruv + 2 * nb);
                    cand_ruv = ruv + 2 * nb;
                }
                /* a candidate matters only above max(top, cur_score) (see score_above); its score
                 * must beat that by its own penalty */
                float pen = prior_penalty(cand, start, prior, prior_sxy, prior_sth);
                float s = score_above(map, &g, cand_ruv, shift, nb, &sc,
                                      (top > cur_score ? top : cur_score) + pen) -
                          pen;
                if (s > top) { /* first maximum wins, as torch.max and GMapping's order */
                    top = s;
                    memcpy(pick, cand, sizeof pick);
                    moved = m;
                }
            }
            back = -1;
            if (top > cur_score) {
                memcpy(cur, pick, sizeof cur);
                cur_score = top;
                back = moved ^ 1; /* MOVES pairs opposites: 0/1, 2/3, 4/5 */
            }
            keep = (cur_score > best) || (refinements < iterations);
        }
        double th = fmod(cur[2] + PI_D, 2.0 * PI_D);
        if (th < 0) th += 2.0 * PI_D;
        poses[3 * p] = cur[0];
        poses[3 * p + 1] = cur[1];
        poses[3 * p + 2] = th - PI_D;
        out_score[p] = cur_score + prior_penalty(cur, start, prior, prior_sxy, prior_sth);
        out_rounds[p] = rounds;
    }
    return failed;
}

/* Target of a non-occupied cell (ix, iy): the mean hit point of the occupied cell in its window
 * nearest to it (offsets in scan order; ties keep the first). Nearest by mean-hit distance, or with
 * by_centres by cell-centre distance, ties by mean-hit distance (occupancy.target_key). */
static int32_t recompute_target(const MapView *map, const Geometry *g, int64_t ix, int64_t iy,
                                const int32_t *offs, int O, int k, float fullness,
                                int by_centres) {
    int best_d2 = -1, bx = 0, by = 0;
    /* A window (half-width k) inside one tile, as for most cells: one table look-up for all of
     * it, then offsets within the tile (the same words read_cell returns). */
    int64_t in = ((iy & TILE_MASK) << TILE_SHIFT) | (ix & TILE_MASK);
    const int32_t *tw = NULL;
    if ((ix & TILE_MASK) >= k && (ix & TILE_MASK) <= TILE_MASK - k && (iy & TILE_MASK) >= k &&
        (iy & TILE_MASK) <= TILE_MASK - k) {
        tw = tile_words(map, flat(g, ix, iy) >> CELL_BITS);
    }
    for (int o = 0; o < O; o++) {
        int32_t dx = offs[2 * o], dy = offs[2 * o + 1];
        int32_t wq = tw ? tw[in + dy * (1 << TILE_SHIFT) + dx] : read_cell(map, flat(g, ix + dx, iy + dy));
        if (!is_occupied(wq, fullness)) continue;
        int32_t cx = dx * SUBCELL + w_tx(wq), cy = dy * SUBCELL + w_ty(wq);
        int d2 = cx * cx + cy * cy;
        if (by_centres) d2 += (dx * dx + dy * dy) << KEY_SHIFT;
        if (best_d2 < 0 || d2 < best_d2) {
            best_d2 = d2;
            bx = cx;
            by = cy;
        }
    }
    int32_t w = tw ? tw[in] : read_cell(map, flat(g, ix, iy));
    return make_word(w_visits(w), w_hits(w), best_d2 >= 0, bx, by);
}

static inline int32_t quantize(float frac) {
    int32_t q = (int32_t)floor_small((frac - 0.5f) * (float)SUBCELL + 0.5f); /* |.| <= 17 */
    return q < Q_MIN ? Q_MIN : (q > Q_MAX ? Q_MAX : q);
}

/* Per-thread scratch reused across calls: a mark byte per cell, cleared after each particle
 * (only the cells touched), so the buffer is zeroed once, when it grows. */
static _Thread_local uint8_t *tl_mark = NULL;
static _Thread_local int64_t tl_cap = 0;

static uint8_t *scratch(int64_t cells) {
    if (cells > tl_cap) {
        free(tl_mark);
        tl_mark = (uint8_t *)calloc((size_t)cells, 1);
        tl_cap = tl_mark ? cells : 0;
    }
    return tl_mark;
}

/* count: beam keeps per-cell accumulators in a list; slot[c] is cell c's entry, valid while
 * mark[c] has M_VISITED (so it needs no clearing). */
static _Thread_local int32_t *tl_slot = NULL;
static _Thread_local int64_t tl_slot_cap = 0;

static int32_t *slot_scratch(int64_t cells) {
    if (cells > tl_slot_cap) {
        free(tl_slot);
        tl_slot = (int32_t *)malloc(sizeof(int32_t) * (size_t)cells);
        tl_slot_cap = tl_slot ? cells : 0;
    }
    return tl_slot;
}

/* Free every thread's scratch (after a run: the buffers are as large as one map's cells). */
void release_scratch(int nthreads) {
#pragma omp parallel num_threads(nthreads)
    {
        free(tl_mark);
        tl_mark = NULL;
        tl_cap = 0;
        free(tl_slot);
        tl_slot = NULL;
        tl_slot_cap = 0;
        free(tl_ruv);
        tl_ruv = NULL;
        tl_ruv_cap = 0;
    }
}

typedef struct {
    int64_t cell;
    int32_t qx, qy;
} Hit;

static int hit_order(const void *a, const void *b) {
    int64_t x = ((const Hit *)a)->cell, y = ((const Hit *)b)->cell;
    return (x > y) - (x < y);
}

/* The shared pool (slam_ann/grid/pool.py). Rows are handed out and taken back under one critical
 * section; reference counts are atomics, so two maps dropping the same shared tile at once agree
 * on which of them releases it. The caller reserved enough rows: C never moves the pool. */
typedef struct {
    int32_t *tiles, *acc, *refcount, *free_stack; /* acc: NULL unless gmapping_mean */
    int64_t *header;
} Pool;

static int32_t pool_take(Pool *pl) {
    int32_t u = -1;
#pragma omp critical(slam_ann_pool)
    {
        if (pl->header[H_FREE] > 0) {
            u = pl->free_stack[--pl->header[H_FREE]];
        } else if (pl->header[H_FRESH] < pl->header[H_CAP]) {
            u = (int32_t)pl->header[H_FRESH]++;
        } else {
            pl->header[H_ERROR] = 1;
        }
    }
    return u;
}

static void pool_give(Pool *pl, int32_t t) {
#pragma omp critical(slam_ann_pool)
    { pl->free_stack[pl->header[H_FREE]++] = t; }
}

#define ACC_ROW (TILE_WORDS * ACC_FIELDS)

/* A tile this map owns alone, copied (shared) or zeroed (never written) first, with its
 * accumulator row (*acc_out; NULL without accumulators). A tile with refcount 1 is never shared
 * again during a map update (sharing only grows in resampling), so the caller may keep the
 * pointers for the rest of this map's update. */
static int32_t *own_tile(Pool *pl, int32_t *tab, int64_t tile, int32_t *spare,
                         int32_t *spare_acc, int32_t **acc_out) {
    int32_t t = tab[tile];
    if (t >= 0 && __atomic_load_n(&pl->refcount[t], __ATOMIC_ACQUIRE) == 1) {
        *acc_out = pl->acc ? pl->acc + (int64_t)t * ACC_ROW : NULL;
        return pl->tiles + ((int64_t)t << CELL_BITS);
    }
    int32_t u = pool_take(pl);
    if (u < 0) { /* flagged in the header; Python raises after the call */
        *acc_out = pl->acc ? spare_acc : NULL;
        return spare;
    }
    int32_t *dst = pl->tiles + ((int64_t)u << CELL_BITS);
    int32_t *adst = pl->acc ? pl->acc + (int64_t)u * ACC_ROW : NULL;
    if (t >= 0) {
        memcpy(dst, pl->tiles + ((int64_t)t << CELL_BITS), sizeof(int32_t) * TILE_WORDS);
        if (adst) memcpy(adst, pl->acc + (int64_t)t * ACC_ROW, sizeof(int32_t) * ACC_ROW);
        if (__atomic_sub_fetch(&pl->refcount[t], 1, __ATOMIC_ACQ_REL) == 0) pool_give(pl, t);
    } else {
        memset(dst, 0, sizeof(int32_t) * TILE_WORDS);
        if (adst) memset(adst, 0, sizeof(int32_t) * ACC_ROW);
    }
    __atomic_store_n(&pl->refcount[u], 1, __ATOMIC_RELEASE);
    tab[tile] = u;
    *acc_out = adst;
    return dst;
}

/* The last tile written, so consecutive cells of a beam skip the table and the refcount. */
typedef struct {
    int64_t tile;
    int32_t *ptr, *acc;
    int32_t *spare, *spare_acc; /* written when the pool ran out (flagged, see own_tile) */
} TileCache;

static inline int32_t *cell_ptr(Pool *pl, int32_t *tab, TileCache *tc, int64_t c) {
    int64_t tile = c >> CELL_BITS;
    if (tile != tc->tile) {
        tc->ptr = own_tile(pl, tab, tile, tc->spare, tc->spare_acc, &tc->acc);
        tc->tile = tile;
    }
    return tc->ptr + (c & CELL_MASK);
}

/* The accumulator of cell c; cell_ptr(c) must be the last cell_ptr call. */
static inline int32_t *cell_acc(const TileCache *tc, int64_t c) {
    return tc->acc + (c & CELL_MASK) * ACC_FIELDS;
}

/* Counts halved together (rounding up) until both fit (occupancy.saturate). */
static inline void saturate(int32_t *v, int32_t *h) {
    while (*v > MAX_VISITS || *h > MAX_HITS) {
        *v = (*v + 1) >> 1;
        *h = (*h + 1) >> 1;
    }
}

/* A mean hit offset moved toward this scan's mean by weight / hits (occupancy.moved_mean). */
static inline int32_t moved_mean(int32_t t, int32_t mean, int32_t weight, int32_t hits) {
    return t + (mean - t) * weight / hits;
}

/* Per-thread buffers of one integrate call, sized for one scan. */
typedef struct {
    int64_t *touched, *hcell, *dirty, *recomputed;
    Hit *hits;
    int32_t *hsum, *acc, *spare, *spare_acc;
    size_t rec_cap;
} Work;

/* Robot-frame samples seen from one particle's rotation r / shift s, BLOCK at a time: per sample
 * its cell's low corner (ix, iy), clamped to keep `border` cells free, and its offset inside the
 * cell (du, dv) = (u - fx, v - fy) from its continuous cell coordinates (u, v). The float work is a
 * loop the compiler vectorises (per sample the same operations, in the same order, as one at a
 * time); the map updates that read the block stay scalar. Samples j of a scan run over the free
 * points [0, F) and then the hit points [F, F + E); the readers take them in order. */
typedef struct {
    int64_t base, end; /* samples [base, end) are in the block */
    int32_t ix[BLOCK], iy[BLOCK];
    float du[BLOCK], dv[BLOCK];
} Samples;

typedef struct {
    const Geometry *g;
    const float *r, *s, *free_pts, *hit_pts;
    int64_t F, E;
    int border;
} Sampler;

static void sample_range(const Sampler *sp, const float *restrict pts, int n, int at,
                         Samples *restrict sm) {
    const float r0 = sp->r[0], r1 = sp->r[1], r2 = sp->r[2], r3 = sp->r[3];
    const float s0 = sp->s[0], s1 = sp->s[1], lo = (float)sp->border;
    const float xhi = (float)(sp->g->width - 1 - sp->border);
    const float yhi = (float)(sp->g->height - 1 - sp->border);
    for (int i = 0; i < n; i++) {
        float px = pts[2 * i], py = pts[2 * i + 1];
        float u = px * r0 + py * r2 + s0;
        float v = px * r1 + py * r3 + s1;
        float fx = floor_clamped(u, lo, xhi), fy = floor_clamped(v, lo, yhi);
        sm->ix[at + i] = (int32_t)fx;
        sm->iy[at + i] = (int32_t)fy;
        sm->du[at + i] = u - fx;
        sm->dv[at + i] = v - fy;
    }
}

/* Sample j's cell index and in-cell offset; j must not decrease between calls. */
static inline int64_t sample_cell(const Sampler *sp, Samples *sm, int64_t j, float *du,
                                  float *dv) {
    if (j >= sm->end) {
        int64_t left = sp->F + sp->E - j;
        int n = left < BLOCK ? (int)left : BLOCK;
        int nf = j < sp->F ? (sp->F - j < n ? (int)(sp->F - j) : n) : 0;
        if (nf > 0) sample_range(sp, sp->free_pts + 2 * j, nf, 0, sm);
        if (n > nf) sample_range(sp, sp->hit_pts + 2 * (j + nf - sp->F), n - nf, nf, sm);
        sm->base = j;
        sm->end = j + n;
    }
    int64_t i = j - sm->base;
    *du = sm->du[i];
    *dv = sm->dv[i];
    return flat(sp->g, sm->ix[i], sm->iy[i]);
}

/* count: scan. Visits once per touched cell, then one hit per endpoint cell; returns the cells
 * whose match-field neighbourhood changed in w->dirty (count in *nd), touched cells in *n. */
static void count_scan(Pool *pool, int32_t *tab, TileCache *tc, const MapView *view,
                       const Geometry *g, uint8_t *mark, Work *w, const float *r, const float *s,
                       const float *free_pts, int64_t F, const float *hit_pts, int64_t E,
                       float fullness, int border, int64_t *n_out, int64_t *nd_out) {
    int64_t n = 0, nh = 0, nd = 0;
    Sampler sp = {g, r, s, free_pts, hit_pts, F, E, border};
    Samples sm;
    sm.base = sm.end = 0;
    /* Visit pass: every crossed or endpoint cell gains one visit, once. */
    for (int64_t j = 0; j < F + E; j++) {
        float du, dv;
        int64_t c = sample_cell(&sp, &sm, j, &du, &dv);
        if (j >= F) { /* this scan's hits: cell and sub-cell position */
            Hit *hp = w->hits + (j - F);
            hp->cell = c;
            hp->qx = pool->acc ? acc_units(du) : quantize(du);
            hp->qy = pool->acc ? acc_units(dv) : quantize(dv);
            mark[c] |= M_HIT;
        }
        if (mark[c] & M_VISITED) continue;
        mark[c] |= M_VISITED;
        int32_t *wp = cell_ptr(pool, tab, tc, c);
        int32_t word = *wp;
        if (is_occupied(word, fullness)) mark[c] |= M_BEFORE;
        w->touched[n++] = c;
        int32_t vv = w_visits(word) + 1, hh = w_hits(word);
        if (vv > MAX_VISITS) {
            vv >>= 1;
            hh >>= 1;
        }
        *wp = make_word(vv, hh, w_has(word), w_tx(word), w_ty(word));
    }
    /* Group the hits by cell (sorted by index): per cell the sum of sub-cell offsets. */
    qsort(w->hits, (size_t)E, sizeof(Hit), hit_order);
    for (int64_t e = 0; e < E; e++) {
        if (nh == 0 || w->hcell[nh - 1] != w->hits[e].cell) {
            w->hcell[nh] = w->hits[e].cell;
            w->hsum[3 * nh] = w->hsum[3 * nh + 1] = w->hsum[3 * nh + 2] = 0;
            nh++;
        }
        w->hsum[3 * (nh - 1)] += w->hits[e].qx;
        w->hsum[3 * (nh - 1) + 1] += w->hits[e].qy;
        w->hsum[3 * (nh - 1) + 2] += 1;
    }
    /* Hit pass: one hit per endpoint cell; occupied cells keep their mean hit point. */
    for (int64_t q = 0; q < nh; q++) {
        int64_t c = w->hcell[q];
        int32_t *wp = cell_ptr(pool, tab, tc, c);
        int32_t word = *wp;
        int32_t vv = w_visits(word), hh = w_hits(word) + 1;
        if (hh > MAX_HITS) {
            hh = (hh + 1) >> 1;
            vv = (vv + 1) >> 1;
        }
        int32_t cnt = w->hsum[3 * q + 2];
        int32_t mx = w->hsum[3 * q] / cnt, my = w->hsum[3 * q + 1] / cnt; /* trunc */
        int before = (mark[c] & M_BEFORE) != 0;
        int32_t probe = make_word(vv, hh, 0, 0, 0);
        int32_t nw, ax = 0, ay = 0;
        if (pool->acc) { /* one hit at the scan's mean position, rounded half up */
            int32_t *a = cell_acc(tc, c);
            accumulate(a, (int32_t)floor_div(2 * (int64_t)w->hsum[3 * q] + cnt, 2 * cnt),
                       (int32_t)floor_div(2 * (int64_t)w->hsum[3 * q + 1] + cnt, 2 * cnt), 1);
            ax = acc_target(a[0], a[2]);
            ay = acc_target(a[1], a[2]);
        }
        if (is_occupied(probe, fullness)) {
            int32_t tx = mx, ty = my;
            if (pool->acc) {
                tx = ax;
                ty = ay;
            } else if (before) {
                tx = moved_mean(w_tx(word), mx, 1, hh);
                ty = moved_mean(w_ty(word), my, 1, hh);
            }
            nw = make_word(vv, hh, 1, tx, ty);
            if (!before || tx != w_tx(word) || ty != w_ty(word)) w->dirty[nd++] = c;
        } else {
            nw = make_word(vv, hh, w_has(word), w_tx(word), w_ty(word));
            if (before) w->dirty[nd++] = c;
        }
        *wp = nw;
    }
    /* Crossed-only cells that stopped being occupied. */
    for (int64_t i = 0; i < n; i++) {
        int64_t c = w->touched[i];
        if ((mark[c] & M_BEFORE) && !(mark[c] & M_HIT) &&
            !is_occupied(read_cell(view, c), fullness)) {
            w->dirty[nd++] = c;
        }
    }
    *n_out = n;
    *nd_out = nd;
}

/* count: beam (GMapping's registerScan). Each beam adds a visit to every cell its samples cross
 * (consecutive samples of one beam in one cell are one crossing) and a visit and a hit to its
 * endpoint cell; counts saturate together. Same outputs as count_scan. */
static void count_beam(Pool *pool, int32_t *tab, TileCache *tc, const Geometry *g,
                       uint8_t *mark, int32_t *slot, Work *w, const float *r, const float *s,
                       const float *free_pts, const int32_t *free_beams, int64_t F,
                       const float *hit_pts, int64_t E, float fullness, int border,
                       int64_t *n_out, int64_t *nd_out) {
    int64_t n = 0, nd = 0, prev = -1;
    Sampler sp = {g, r, s, free_pts, hit_pts, F, E, border};
    Samples sm;
    sm.base = sm.end = 0;
    for (int64_t j = 0; j < F + E; j++) {
        float du, dv;
        int64_t c = sample_cell(&sp, &sm, j, &du, &dv);
        if (j < F) {
            int repeat = j > 0 && c == prev && free_beams[j] == free_beams[j - 1];
            prev = c;
            if (repeat) continue;
        }
        if (!(mark[c] & M_VISITED)) {
            mark[c] |= M_VISITED;
            slot[c] = (int32_t)n;
            w->touched[n] = c;
            memset(w->acc + 4 * n, 0, sizeof(int32_t) * 4);
            n++;
        }
        int32_t *a = w->acc + 4 * (int64_t)slot[c];
        a[0] += 1; /* visits */
        if (j >= F) {
            a[1] += 1; /* hits and their sub-cell offsets */
            a[2] += pool->acc ? acc_units(du) : quantize(du);
            a[3] += pool->acc ? acc_units(dv) : quantize(dv);
        }
    }
    for (int64_t i = 0; i < n; i++) {
        int64_t c = w->touched[i];
        const int32_t *a = w->acc + 4 * i;
        int32_t *wp = cell_ptr(pool, tab, tc, c);
        int32_t word = *wp;
        int before = is_occupied(word, fullness);
        int32_t vv = w_visits(word) + a[0], hh = w_hits(word) + a[1];
        saturate(&vv, &hh);
        int32_t probe = make_word(vv, hh, 0, 0, 0);
        int occ = is_occupied(probe, fullness);
        int32_t tx = w_tx(word), ty = w_ty(word);
        int take;
        if (pool->acc) {
            /* GMapping's PointAccumulator: every beam's hit adds its position and one to the
             * count; any occupied cell (it has hits, so a count) targets its own mean. */
            int32_t *ac = cell_acc(tc, c);
            accumulate(ac, a[2], a[3], a[1]);
            take = occ;
            if (take) {
                tx = acc_target(ac[0], ac[2]);
                ty = acc_target(ac[1], ac[2]);
            }
        } else if ((take = occ && a[1] > 0)) { /* an occupied cell hit this scan moves its mean */
            int32_t mx = a[2] / a[1], my = a[3] / a[1]; /* trunc */
            int32_t weight = a[1] < hh ? a[1] : hh;
            tx = before ? moved_mean(w_tx(word), mx, weight, hh) : mx;
            ty = before ? moved_mean(w_ty(word), my, weight, hh) : my;
        }
        *wp = make_word(vv, hh, w_has(word) || take, tx, ty);
        if ((take && (!before || tx != w_tx(word) || ty != w_ty(word))) || (before && !occ)) {
            w->dirty[nd++] = c;
        }
    }
    *n_out = n;
    *nd_out = nd;
}

/* One scan into every particle's map. rot (P, 4), shift (P, 2); free_pts (F, 2), hit_pts (E, 2)
 * robot-frame points; free_beams (F,) the beam of each free sample, or NULL for count: scan;
 * offs (O, 2) the window; by_centres: the match field ranks targets by cell-centre distance.
 * Cells are logical indices within a map. */
int64_t integrate(int32_t *tiles, int32_t *acc, int32_t *table, int64_t tiles_per_map,
               int64_t width, int64_t height, int64_t tiles_x, int32_t *refcount,
               int32_t *free_stack,
               int64_t *header, int64_t P, const float *rot, const float *shift,
               const float *free_pts, int64_t F, const int32_t *free_beams, const float *hit_pts,
               int64_t E, const int32_t *offs, int O, float fullness, int border, int by_centres,
               int nthreads) {
    Geometry g = {width, height, tiles_x, tiles_per_map};
    Pool pool = {tiles, acc, refcount, free_stack, header};
    const int64_t map_words = tiles_per_map << CELL_BITS;
    int k = 0; /* the window's half-width */
    for (int o = 0; o < 2 * O; o++) {
        int a = offs[o] < 0 ? -offs[o] : offs[o];
        if (a > k) k = a;
    }
    int64_t failed = 0;
#pragma omp parallel num_threads(nthreads)
    {
        uint8_t *mark = scratch(map_words);
        int32_t *slot = free_beams ? slot_scratch(map_words) : NULL;
        Work w = {0};
        w.touched = (int64_t *)malloc(sizeof(int64_t) * (size_t)(F + E + 1));
        w.hits = (Hit *)malloc(sizeof(Hit) * (size_t)(E + 1));
        w.hcell = (int64_t *)malloc(sizeof(int64_t) * (size_t)(E + 1));
        w.hsum = (int32_t *)malloc(sizeof(int32_t) * 3 * (size_t)(E + 1));
        w.acc = free_beams ? (int32_t *)malloc(sizeof(int32_t) * 4 * (size_t)(F + E + 1)) : NULL;
        w.dirty = (int64_t *)malloc(sizeof(int64_t) * (size_t)(F + E + 1));
        w.spare = (int32_t *)malloc(sizeof(int32_t) * TILE_WORDS);
        w.spare_acc = acc ? (int32_t *)malloc(sizeof(int32_t) * ACC_ROW) : NULL;
        /* A thread without its buffers takes its share of particles and leaves them alone: the
         * call reports the failure and the run stops, so no map is read half-updated. */
        int ok = 1;
        if (!mark) { note_failure(&failed, (size_t)map_words); ok = 0; }
        if (free_beams && !slot) { note_failure(&failed, sizeof(int32_t) * (size_t)map_words); ok = 0; }
        if (!w.touched || !w.dirty || (free_beams && !w.acc)) {
            note_failure(&failed, sizeof(int64_t) * (size_t)(F + E + 1));
            ok = 0;
        }
        if (!w.hits || !w.hcell || !w.hsum || !w.spare || (acc && !w.spare_acc)) {
            note_failure(&failed, sizeof(Hit) * (size_t)(E + 1));
            ok = 0;
        }
#pragma omp for schedule(dynamic, 1)
        for (int64_t p = 0; p < P; p++) {
            if (!ok) continue;
            int32_t *tab = table + p * tiles_per_map;
            MapView view = {tiles, acc, tab};
            TileCache tc = {-1, NULL, NULL, w.spare, w.spare_acc};
            const float *r = rot + 4 * p, *s = shift + 2 * p;
            int64_t n = 0, nd = 0, nrec = 0;
            if (free_beams) {
                count_beam(&pool, tab, &tc, &g, mark, slot, &w, r, s, free_pts, free_beams, F,
                           hit_pts, E, fullness, border, &n, &nd);
            } else {
                count_scan(&pool, tab, &tc, &view, &g, mark, &w, r, s, free_pts, F, hit_pts, E,
                           fullness, border, &n, &nd);
            }
            /* Match field: every non-occupied cell in a dirty cell's window recomputes its target.
             * The cell coordinates of a dirty cell are recovered from its flat index. */
            for (int64_t i = 0; i < nd; i++) {
                int64_t c = w.dirty[i];
                int64_t tile = c >> CELL_BITS, in = c & CELL_MASK;
                int64_t ix = (tile % tiles_x) * (1 << TILE_SHIFT) + (in & TILE_MASK);
                int64_t iy = (tile / tiles_x) * (1 << TILE_SHIFT) + (in >> TILE_SHIFT);
                for (int o = 0; o < O; o++) {
                    int64_t cx = ix + offs[2 * o], cy = iy + offs[2 * o + 1];
                    int64_t cc = flat(&g, cx, cy);
                    if (mark[cc] & M_RECOMPUTED) continue;
                    if (is_occupied(read_cell(&view, cc), fullness)) continue;
                    int32_t nw =
                        recompute_target(&view, &g, cx, cy, offs, O, k, fullness, by_centres);
                    *cell_ptr(&pool, tab, &tc, cc) = nw;
                    mark[cc] |= M_RECOMPUTED;
                    if ((size_t)nrec >= w.rec_cap) {
                        size_t cap = w.rec_cap ? 2 * w.rec_cap : 4096;
                        int64_t *grown = (int64_t *)realloc(w.recomputed, sizeof(int64_t) * cap);
                        if (!grown) {
                            note_failure(&failed, sizeof(int64_t) * cap);
                            ok = 0;
                            break;
                        }
                        w.recomputed = grown;
                        w.rec_cap = cap;
                    }
                    w.recomputed[nrec++] = cc;
                }
                if (!ok) break;
            }
            for (int64_t i = 0; i < n; i++) mark[w.touched[i]] = 0;
            for (int64_t i = 0; i < nrec; i++) mark[w.recomputed[i]] = 0;
        }
        free(w.touched);
        free(w.hits);
        free(w.hcell);
        free(w.hsum);
        free(w.acc);
        free(w.dirty);
        free(w.spare);
        free(w.spare_acc);
        free(w.recomputed);
    }
    return failed;
}
