
    {  /* kernel @K@: explicit */
      double hk = @FRAC@ * hs[i], *t;
@CHAIN@
      arg[0] = za; arg[1] = &hk; res[0] = zb;
      k@K@_out(arg, res, iw, wrk, 0);
      t = za; za = zb; zb = t;
    }
