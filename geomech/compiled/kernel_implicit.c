
    {  /* kernel @K@: implicit, nw = @KNW@ */
      double hk = @FRAC@ * hs[i], rn, rp = INFINITY, drop = 1.0, *t;
      long it = 0, nh = 0;
      int accelerate = 0, reuse = @REUSE@ && have@K@;  /* iterate with the last step's dr/dw */
      arg[0] = za; arg[1] = &hk; res[0] = w; res[1] = jn;
      k@K@_guess(arg, res, iw, wrk, 0);
      arg[0] = w; arg[1] = za; arg[2] = &hk; res[0] = r;
      k@K@_res(arg, res, iw, wrk, 0);
      rn = gm_norm(r, @KNW@, za);
      while (!gm_converged(rn, rp, drop, tol, floor_, @CHORD@ || reuse)) {
        if (reuse && it >= 1 && rn > floor_ && rn > @SLOW@ * rp) reuse = 0;  /* slow: Newton from here */
        if (it >= max_iter || !(rn < 1e300) || (@CHORD@ && it >= 2 && rn > floor_ && rn > @SLOW@ * rp)) {
          ok = 0;
          break;
        }
        if (reuse) {
          gm_lu_step(@KNW@, lu@K@, piv@K@, w, r, w2);
        } else {
          arg[0] = w; arg[1] = r; arg[2] = jn; arg[3] = za; arg[4] = &hk; res[0] = w2;
          k@K@_corr(arg, res, iw, wrk, 0);
        }
        if (@CHORD@ && accelerate) {  /* the chord is slow: keep iterates and steps, accelerate */
          double *hx = hist + (nh % 3) * @KNW@, *hf = hist + (3 + nh % 3) * @KNW@;
          for (j = 0; j < @KNW@; j++) { hx[j] = w[j]; hf[j] = w2[j] - w[j]; }
          nh++;
          if (nh >= 3)
            gm_anderson(@KNW@, hist + ((nh - 3) % 3) * @KNW@, hist + ((nh - 2) % 3) * @KNW@,
                        hist + ((nh - 1) % 3) * @KNW@, hist + (3 + (nh - 3) % 3) * @KNW@,
                        hist + (3 + (nh - 2) % 3) * @KNW@, hist + (3 + (nh - 1) % 3) * @KNW@, w2);
        }
        t = w; w = w2; w2 = t;
        rp = rn;
        arg[0] = w; arg[1] = za; arg[2] = &hk; res[0] = r;
        k@K@_res(arg, res, iw, wrk, 0);
        rn = gm_norm(r, @KNW@, za);
        if (rn < drop * rp) drop = rn / rp;
        if (@CHORD@ && rn > @ACCEL@ * rp) accelerate = 1;
        it++;
      }
      if ((@CHORD@ || reuse) && ok && rn > 0) {  /* polish: one more correction (see the docstring) */
        if (reuse) {
          gm_lu_step(@KNW@, lu@K@, piv@K@, w, r, w2);
        } else {
          arg[0] = w; arg[1] = r; arg[2] = jn; arg[3] = za; arg[4] = &hk; res[0] = w2;
          k@K@_corr(arg, res, iw, wrk, 0);
        }
        t = w; w = w2; w2 = t;
        it++;
      }
      total += it;
@CHAIN@
      arg[0] = w; arg[1] = za; arg[2] = &hk; res[0] = zb;
      k@K@_out(arg, res, iw, wrk, 0);
      t = za; za = zb; zb = t;
      if (!ok) {
        if (@JAC@) memcpy(jac, sT + N2 * N2, sizeof(double) * N2 * N2);
        memcpy(zout, za, sizeof(double) * N2); its[i] = total; info[0] = 1; GM_FREE; return i;
      }
    }
