      if (ok) {  /* the step Jacobian of kernel @K@ at its converged unknowns */
        arg[0] = w; arg[1] = za; arg[2] = &hk; res[0] = sA; res[1] = sB; res[2] = sC; res[3] = sE;
        k@K@_sens(arg, res, iw, wrk, 0);
        if (!gm_chain(@KNW@, sA, sB, sC, sE, jac, sT, piv@K@)) ok = 0;
        else if (@REUSE@) { memcpy(lu@K@, sA, sizeof(double) * @KNW@ * @KNW@); have@K@ = 1; }
      }