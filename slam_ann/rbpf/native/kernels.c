/*
 * slam-ann native CPU kernels: the RBPF's two hot loops fused by hand.
 *
 * These compute exactly what the tensor programs in slam_ann/rbpf/{likelihood,scanmatch}.py and
 * slam_ann/grid/occupancy.py compute (those stay the reference and the GPU path), one particle per
 * OpenMP task:
 *   - score_poses: sum over beams of a per-cell lookup-table value at each endpoint;
 *   - climb:       GMapping's hill climb (ScanMatcher::optimize) for every particle;
 *   - integrate:   one scan into every particle's map (visits, hits, match field), each cell
 *                  counted at most once per scan.
 * Cell words are int16: visits << 8 | hits << 4 | near (see slam_ann/grid/cells.py).
 * Arithmetic mirrors the torch code operation by operation (float32 endpoints, no FMA
 * contraction: build with -ffp-contract=off) so cell indices agree bit for bit.
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#ifdef _OPENMP
#include <omp.h>
#endif

#define NEAR_MASK 0xF
#define PI_D 3.14159265358979323846
#define MAX_VISITS 255
#define MAX_HITS 15

static inline float clampf(float x, float lo, float hi) {
    return x < lo ? lo : (x > hi ? hi : x);
}

static inline float point_value(const int16_t *map, int64_t H, int64_t W, float u, float v,
                                const float *lut, int bilinear) {
    if (!bilinear) {
        int64_t ix = (int64_t)clampf(floorf(u), 0.0f, (float)(W - 1));
        int64_t iy = (int64_t)clampf(floorf(v), 0.0f, (float)(H - 1));
        return lut[map[iy * W + ix] & NEAR_MASK];
    }
    float uu = u - 0.5f, vv = v - 0.5f;
    float x0 = floorf(uu), y0 = floorf(vv);
    float fx = clampf(uu - x0, 0.0f, 1.0f), fy = clampf(vv - y0, 0.0f, 1.0f);
    int64_t i = (int64_t)clampf(y0, 0.0f, (float)(H - 2)) * W +
                (int64_t)clampf(x0, 0.0f, (float)(W - 2));
    float v00 = lut[map[i] & NEAR_MASK], v10 = lut[map[i + 1] & NEAR_MASK];
    float v01 = lut[map[i + W] & NEAR_MASK], v11 = lut[map[i + W + 1] & NEAR_MASK];
    float bottom = v00 + fx * (v10 - v00);
    float top = v01 + fx * (v11 - v01);
    return bottom + fy * (top - bottom);
}

static float score_one(const int16_t *map, int64_t H, int64_t W, const float rot[4],
                       const float shift[2], const float *pts, int64_t B, const float *lut,
                       int bilinear) {
    double acc = 0.0;
    for (int64_t b = 0; b < B; b++) {
        float px = pts[2 * b], py = pts[2 * b + 1];
        float u = px * rot[0] + py * rot[2] + shift[0];
        float v = px * rot[1] + py * rot[3] + shift[1];
        acc += point_value(map, H, W, u, v, lut, bilinear);
    }
    return (float)acc;
}

/* rot (R, 4) = [r00, r01, r10, r11] and shift (R, 2), as slam_ann.grid.frame.grid_transform. */
void score_poses(const int16_t *words, int64_t H, int64_t W, const int64_t *map_ids,
                 const float *rot, const float *shift, int64_t R, const float *pts, int64_t B,
                 const float *lut, int bilinear, float *out, int nthreads) {
#pragma omp parallel for schedule(dynamic, 4) num_threads(nthreads)
    for (int64_t r = 0; r < R; r++) {
        out[r] = score_one(words + map_ids[r] * H * W, H, W, rot + 4 * r, shift + 2 * r, pts, B,
                           lut, bilinear);
    }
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

static float score_pose(const int16_t *map, int64_t H, int64_t W, const double pose[3],
                        const double origin[2], double res, const float *pts, int64_t B,
                        const float *lut, int bilinear) {
    float rot[4], shift[2];
    pose_frame(pose, origin, res, rot, shift);
    return score_one(map, H, W, rot, shift, pts, B, lut, bilinear);
}

/* GMapping's moves: Front, Back, Left, Right, TurnLeft, TurnRight (map frame). */
static const double MOVES[6][3] = {{1, 0, 0}, {-1, 0, 0}, {0, -1, 0},
                                   {0, 1, 0}, {0, 0, 1},  {0, 0, -1}};

void climb(const int16_t *words, int64_t H, int64_t W, int64_t P, double *poses,
           const double *origin, double res, const float *pts, int64_t B, const float *lut,
           int bilinear, double lstep, double astep, int iterations, int max_rounds,
           float *out_score, int32_t *out_rounds, int nthreads) {
#pragma omp parallel for schedule(dynamic, 1) num_threads(nthreads)
    for (int64_t p = 0; p < P; p++) {
        const int16_t *map = words + p * H * W;
        double cur[3] = {poses[3 * p], poses[3 * p + 1], poses[3 * p + 2]};
        float cur_score = score_pose(map, H, W, cur, origin, res, pts, B, lut, bilinear);
        float best = -1.0f;
        double steps[3] = {lstep, lstep, astep};
        int refinements = 0, rounds = 0;
        int keep = 1;
        while (keep && rounds < max_rounds) {
            rounds++;
            if (best >= cur_score) {
                refinements++;
                steps[0] *= 0.5;
                steps[1] *= 0.5;
                steps[2] *= 0.5;
            }
            best = cur_score;
            double pick[3] = {cur[0], cur[1], cur[2]};
            float top = -INFINITY;
            for (int m = 0; m < 6; m++) {
                double cand[3];
                for (int d = 0; d < 3; d++) cand[d] = cur[d] + MOVES[m][d] * steps[d];
                float s = score_pose(map, H, W, cand, origin, res, pts, B, lut, bilinear);
                if (s > top) { /* first maximum wins, as torch.max and GMapping's order */
                    top = s;
                    memcpy(pick, cand, sizeof pick);
                }
            }
            if (top > cur_score) {
                memcpy(cur, pick, sizeof cur);
                cur_score = top;
            }
            keep = (cur_score > best) || (refinements < iterations);
        }
        double th = fmod(cur[2] + PI_D, 2.0 * PI_D);
        if (th < 0) th += 2.0 * PI_D;
        poses[3 * p] = cur[0];
        poses[3 * p + 1] = cur[1];
        poses[3 * p + 2] = th - PI_D;
        out_score[p] = cur_score;
        out_rounds[p] = rounds;
    }
}

static inline int is_occupied(int32_t w, float fullness) {
    int32_t v = (w >> 8) & 0xFF, h = (w >> 4) & MAX_HITS;
    return v > 0 && (float)h > fullness * (float)v;
}

static inline int64_t cell_of(float px, float py, const float rot[4], const float shift[2],
                              int64_t H, int64_t W, int border) {
    float u = px * rot[0] + py * rot[2] + shift[0];
    float v = px * rot[1] + py * rot[3] + shift[1];
    int64_t ix = (int64_t)clampf(floorf(u), (float)border, (float)(W - 1 - border));
    int64_t iy = (int64_t)clampf(floorf(v), (float)border, (float)(H - 1 - border));
    return iy * W + ix;
}

static void raise_near(int16_t *map, int64_t q, const int64_t *offs, const int32_t *near_o,
                       int O) {
    for (int o = 0; o < O; o++) {
        int64_t c = q + offs[o];
        int32_t w = map[c];
        if ((w & NEAR_MASK) < near_o[o]) map[c] = (int16_t)((w & ~NEAR_MASK) | near_o[o]);
    }
}

static void recompute_near(int16_t *map, int64_t q, const int64_t *offs, const int32_t *near_o,
                           int O, float fullness) {
    for (int o = 0; o < O; o++) {
        int64_t c = q + offs[o];
        int32_t best = 0;
        for (int k = 0; k < O; k++) {
            if (near_o[k] > best && is_occupied(map[c + offs[k]], fullness)) best = near_o[k];
        }
        int32_t w = map[c];
        map[c] = (int16_t)((w & ~NEAR_MASK) | best);
    }
}

/* rot (P, 4), shift (P, 2) per particle; offs (O, 2) int32 window (dx, dy), near_o (O,). */
void integrate(int16_t *words, int64_t H, int64_t W, int64_t P, const float *rot,
               const float *shift, const float *free_pts, int64_t F, const float *hit_pts,
               int64_t E, const int32_t *offs_xy, const int32_t *near_o, int O, float fullness,
               int border, int nthreads) {
    int64_t *offs = (int64_t *)malloc(sizeof(int64_t) * (O > 0 ? O : 1));
    for (int o = 0; o < O; o++) offs[o] = (int64_t)offs_xy[2 * o + 1] * W + offs_xy[2 * o];
#pragma omp parallel num_threads(nthreads)
    {
        uint8_t *mark = (uint8_t *)calloc((size_t)(H * W), 1);
        int64_t *touched = (int64_t *)malloc(sizeof(int64_t) * (size_t)(F + E + 1));
        uint8_t *before = (uint8_t *)malloc((size_t)(F + E + 1));
        int64_t *hits = (int64_t *)malloc(sizeof(int64_t) * (size_t)(E + 1));
#pragma omp for schedule(dynamic, 1)
        for (int64_t p = 0; p < P; p++) {
            int16_t *map = words + p * H * W;
            const float *r = rot + 4 * p, *s = shift + 2 * p;
            int64_t n = 0;
            /* Visit pass: every crossed or endpoint cell, once. */
            for (int64_t j = 0; j < F + E; j++) {
                const float *pt = j < F ? free_pts + 2 * j : hit_pts + 2 * (j - F);
                int64_t c = cell_of(pt[0], pt[1], r, s, H, W, border);
                if (j >= F) hits[j - F] = c;
                if (mark[c]) continue;
                mark[c] = 1;
                int32_t w = map[c];
                int32_t v = (w >> 8) & 0xFF, h = (w >> 4) & MAX_HITS, nr = w & NEAR_MASK;
                before[n] = (uint8_t)is_occupied(w, fullness);
                touched[n++] = c;
                v += 1;
                if (v > MAX_VISITS) {
                    v >>= 1;
                    h >>= 1;
                }
                map[c] = (int16_t)((v << 8) | (h << 4) | nr);
            }
            /* Hit pass: every endpoint cell of a beam shorter than max_urange, once. */
            for (int64_t e = 0; e < E; e++) {
                int64_t c = hits[e];
                if (mark[c] & 2) continue;
                mark[c] |= 2;
                int32_t w = map[c];
                int32_t v = (w >> 8) & 0xFF, h = (w >> 4) & MAX_HITS, nr = w & NEAR_MASK;
                h += 1;
                if (h > MAX_HITS) {
                    h = (h + 1) >> 1;
                    v = (v + 1) >> 1;
                }
                map[c] = (int16_t)((v << 8) | (h << 4) | nr);
            }
            /* Match field: raise around cells that became occupied, recompute around cells that
             * stopped being occupied (the result depends only on the final occupancy). */
            for (int64_t i = 0; i < n; i++) {
                int64_t c = touched[i];
                int now = is_occupied(map[c], fullness);
                if (now && !before[i]) raise_near(map, c, offs, near_o, O);
            }
            for (int64_t i = 0; i < n; i++) {
                int64_t c = touched[i];
                int now = is_occupied(map[c], fullness);
                if (!now && before[i]) recompute_near(map, c, offs, near_o, O, fullness);
                mark[c] = 0;
            }
        }
        free(mark);
        free(touched);
        free(before);
        free(hits);
    }
    free(offs);
}
